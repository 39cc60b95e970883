"""Strict TOML configuration: every shipped file loads, every mistake names its key."""

import dataclasses
import tomllib
from pathlib import Path

import pytest

from companion.config import (
    Config,
    ConfigError,
    LandmarkConfig,
    load_config,
    parse_config,
    pipeline_settings,
)
from companion.settings import DetectorSettings, EstimateSettings

LM = {"name": "mast", "lat_deg": 50.0, "lon_deg": 30.0, "bearing_deg": 12.5, "sigma_bearing_deg": 0.01}
CONFIGS = sorted((Path(__file__).parent.parent / "configs").glob("*.toml"))


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_every_shipped_config_loads(path):
    load_config(path)


def _commented_keys(text: str) -> dict[str, set[str]]:
    """Keys written in configs/default.toml, commented out or not, per section."""
    out: dict[str, set[str]] = {}
    section = ""
    for line in text.splitlines():
        s = line.lstrip("# ").split("#", 1)[0].strip()
        if s.startswith("[") and s.endswith("]"):
            section = s.strip("[]")
            out.setdefault(section, set())
        elif "=" in s and section and not s.startswith(("e.g", "Copy")):
            out[section].add(s.split("=", 1)[0].strip())
    return out


def test_default_toml_documents_every_key_with_the_real_default():
    text = (Path(__file__).parent.parent / "configs" / "default.toml").read_text()
    documented = _commented_keys(text)
    sections = {f.name: type(getattr(Config(), f.name)) for f in dataclasses.fields(Config)}
    sections["landmark"] = LandmarkConfig
    for name, cls in sections.items():
        assert {x.name for x in dataclasses.fields(cls)} == documented[name], name
    # The uncommented values are exactly the built-in defaults.
    assert parse_config(tomllib.loads(text)) == Config()


@pytest.mark.parametrize(
    ("doc", "message"),
    [
        ({"imu": {"gyro_bias": 1.0}}, "imu.gyro_bias: unknown key"),
        ({"imu": {"gyro_bias_deg_h": "0.003"}}, "imu.gyro_bias_deg_h: expected a number"),
        ({"imu": {"gyro_bias_deg_h": -1.0}}, r"imu.gyro_bias_deg_h: -1.0 is outside \[0.0"),
        ({"imu": {"message": "RAW"}}, "imu.message: 'RAW' is not one of auto, HIGHRES_IMU"),
        ({"inject": {"max_sigma_m": True}}, "inject.max_sigma_m: expected a number"),
        ({"inject": {"mode": "origin+gps"}}, "inject.mode: 'origin\\+gps' must be 'none' or any of"),
        ({"mavlink": {"source_system": 1.5}}, "mavlink.source_system: expected an integer"),
        ({"mavlink": {"signing_key_hex": "abc"}}, "mavlink.signing_key_hex: expected 64 hex digits"),
        ({"zenoh": {"connect": "tcp/127.0.0.1:7447"}}, "zenoh.connect: expected a list"),
        ({"zenoh": {"key_prefix": "a/*"}}, "zenoh.key_prefix: 'a/\\*' must be a plain key"),
        ({"zenoh": {"mode": "server"}}, "zenoh.mode: 'server' is not one of peer"),
        ({"landmark": [{"name": "m", "lat_deg": 50.0}]}, r"landmark\[0\].lon_deg: required"),
        ({"landmark": [{"name": "m", "lat_deg": 95.0, "lon_deg": 1.0, "bearing_deg": 0.0,
                        "sigma_bearing_deg": 0.1}]}, r"landmark\[0\].lat_deg: 95.0 is outside"),
        ({"landmark": {"name": "m"}}, "landmark: expected \\[\\[landmark\\]\\] tables"),
        ({"landmark": [{**LM, "range_m": 3520.0}]},
         r"landmark\[0\]: range_m without sigma_range_m: a range needs its 1-sigma \(give both or neither\)"),
        ({"landmark": [{**LM, "sigma_range_m": 2.0}]}, r"landmark\[0\]: sigma_range_m without range_m"),
        ({"landmark": [{**LM, "range_m": 0.0, "sigma_range_m": 2.0}]},
         r"landmark\[0\].range_m: 0.0 is outside"),
        ({"landmark": [{**LM, "range_m": 3520.0, "sigma_range_m": 0.0}]},
         r"landmark\[0\].sigma_range_m: 0.0 is outside"),
        ({"landmark": [{**LM, "range_m": 3520.0, "sigma_range_m": 2.0, "max_range_m": 3000.0}]},
         r"landmark\[0\]: range_m 3520 is beyond max_range_m 3000"),
        ({"landmark": [{**LM, "sigma_bearing_deg": 0.0}]},
         r"landmark\[0\].sigma_bearing_deg: 0.0 is outside"),
        ({"gnss": {}}, "gnss: unknown section"),
        ({"\n": None}, r"'\\n': unknown section"),  # found by tests/test_fuzz.py: one line
        ({"imu": {"a b": 1}}, r"imu.'a b': unknown key"),
        ({"vehicle": {"baro_altitude": 1}}, "vehicle.baro_altitude: expected true or false"),
        ({"service": {"record_tlog": 3}}, "service.record_tlog: expected a string"),
        ({"imu": 3}, "imu: expected a table"),
        ({"detector": {"max_outage_s": 0.5}}, r"detector.max_outage_s: 0.5 is outside \[1.0"),
        ({"estimate": {"update_interval_s": 5000.0}}, r"estimate.update_interval_s: 5000.0 is outside"),
        ({"zenoh": {"key_prefix": "a//b"}}, "zenoh.key_prefix: 'a//b' must not begin or end"),
        ({"zenoh": {"key_prefix": "garbage/"}}, "zenoh.key_prefix: 'garbage/' must not begin or end"),
        ({"zenoh": {"connect": ["tcp/127.0.0.1:99999"]}}, "zenoh.connect: .* port in 1..65535"),
        ({"zenoh": {"listen": ["garbage/"]}}, "zenoh.listen: 'garbage/' protocol 'garbage' is not one of"),
        ({"zenoh": {"connect": ["tcp/999.1.1.1:7447"]}}, "'999.1.1.1' is not an IP address or host name"),
    ],
)
def test_mistakes_name_the_key(doc, message):
    with pytest.raises(ConfigError, match=message):
        parse_config(doc)


def test_file_errors_are_one_line(tmp_path):
    with pytest.raises(ConfigError, match="config file not found"):
        load_config(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[imu\nmessage = 1")
    with pytest.raises(ConfigError, match="not valid TOML") as exc:
        load_config(bad)
    assert "\n" not in str(exc.value)
    bad.write_text("[imu]\nmessage = " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(ConfigError, match="nested too deep"):
        load_config(bad)
    bad.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ConfigError, match="cannot read config"):
        load_config(bad)


def test_a_config_that_is_not_a_small_regular_file_is_refused_at_once(tmp_path):
    """A FIFO blocked start-up (and SIGTERM) waiting for a writer; /dev/zero never ends."""
    import os
    import time

    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    zero = tmp_path / "zero.toml"
    zero.symlink_to("/dev/zero")
    big = tmp_path / "big.toml"
    big.write_text("# " + "x" * (2 << 20) + "\n")
    for path, why in ((fifo, "not a regular file"), (zero, "not a regular file"), (big, "more than")):
        t0 = time.monotonic()
        with pytest.raises(ConfigError, match=why) as exc:
            load_config(path)
        assert time.monotonic() - t0 < 1.0 and str(path) in str(exc.value)


def test_inject_modes_parse():
    cfg = parse_config({"inject": {"mode": "origin+home+gps_input"}})
    assert cfg.inject.modes == {"origin", "home", "gps_input"}
    assert parse_config({"inject": {"mode": "none"}}).inject.modes == frozenset()


def test_every_setting_reaches_the_pipeline_under_its_own_name():
    for section, cls in (("detector", DetectorSettings), ("estimate", EstimateSettings)):
        values = {f.name: f.default * 2 for f in dataclasses.fields(cls) if f.metadata.get("lo") is not None}
        settings = pipeline_settings(parse_config({section: values}))
        for name, value in values.items():
            assert getattr(getattr(settings, section), name) == pytest.approx(value), f"{section}.{name}"


def test_a_ranged_landmark_reaches_the_pipeline_with_both_altitudes():
    ranged = {**LM, "alt_m": 180.0, "range_m": 3520.0, "sigma_range_m": 2.0}
    cfg = parse_config({"landmark": [ranged, LM | {"name": "b"}], "vehicle": {"alt_m": 150.0}})
    ranged, bare = pipeline_settings(cfg).landmarks
    assert (ranged.alt_m, ranged.range_m, ranged.sigma_range_m) == (180.0, 3520.0, 2.0)
    assert (bare.alt_m, bare.range_m, bare.sigma_range_m) == (None, None, None)
    assert pipeline_settings(cfg).alt_m == 150.0


def _numeric_keys():
    """(section, key, is landmark) of every number in the schema."""
    import typing

    from companion.config import Config, LandmarkConfig

    out = []
    for sec in dataclasses.fields(Config):
        cls = LandmarkConfig if sec.name == "landmark" else sec.type if isinstance(sec.type, type) else None
        cls = cls or typing.get_type_hints(Config)[sec.name]
        for f in dataclasses.fields(cls):
            hint = typing.get_type_hints(cls)[f.name]
            if {float, int} & {hint, *typing.get_args(hint)}:
                out.append((sec.name, f.name))
    return out


@pytest.mark.parametrize(("section", "key"), _numeric_keys())
def test_a_huge_integer_anywhere_is_one_line_naming_the_key(section, key):
    """A 400-digit integer (TOML takes it) in any numeric key: ConfigError naming that key, never
    an internal error (OverflowError: "int too large to convert to float" was exit 1)."""
    huge = 10**400
    table = {"name": "m", "lat_deg": 1.0, "lon_deg": 2.0, "bearing_deg": 3.0, "sigma_bearing_deg": 0.1}
    doc = {"landmark": [{**table, key: huge}]} if section == "landmark" else {section: {key: huge}}
    with pytest.raises(ConfigError) as exc:
        parse_config(doc)
    msg = str(exc.value)
    where = f"landmark[0].{key}" if section == "landmark" else f"{section}.{key}"
    assert msg.startswith(where) and "\n" not in msg and "about 401 digits" in msg
