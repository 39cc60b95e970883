"""Sightings taken during a rest: the checks (one rule per setting, as [[landmark]]), the pipeline
applying one to the current rest and solving again at once, replay with a sightings file against
the same landmark configured, and live: `companion sight` over Zenoh, and a sighting sent to a
running service through a lossy radio (both autopilot personalities), whose recording replayed
with the same sightings gives the same fix."""

from __future__ import annotations

import io
import json
import math
import re
import subprocess
import sys
import threading
import time

import pytest
from helpers_compare import assert_close_nested
from helpers_live import live_config, phase, run_live, simulate_rest
from helpers_net import REPO, free_tcp_port, free_udp_port, tcp_listening, wait_until
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.config import LandmarkConfig, parse_config
from companion.pipeline import FixUpdate, ImuBatch, Pipeline, StateChanged
from companion.replay import load_sightings, replay_log
from companion.service.bus import BusSettings, sight
from companion.solve.sighting import SightingError, parse_sighting

MAST = LandmarkConfig("mast", 48.5, 30.6, 23.0, 0.01, alt_m=180.0)


def test_a_configured_landmark_takes_its_position_from_the_config():
    doc = '{"landmark": "mast", "bearing_deg": 41.5, "range_m": 3000, "sigma_range_m": 2}'
    s = parse_sighting(doc, [MAST])
    assert (s.landmark.lat_deg, s.landmark.lon_deg, s.landmark.alt_m) == (48.5, 30.6, 180.0)
    assert (s.landmark.bearing_deg, s.landmark.sigma_bearing_deg) == (41.5, 0.01)  # its sigma kept
    assert (s.landmark.range_m, s.landmark.sigma_range_m) == (3000.0, 2.0)
    new = parse_sighting({"landmark": "tower", "bearing_deg": -10, "sigma_bearing_deg": 0.05,
                          "lat_deg": 48.4, "lon_deg": 30.5}, [MAST])  # fmt: skip
    assert new.landmark.name == "tower" and new.landmark.lat_deg == 48.4


@pytest.mark.parametrize(("doc", "why"), [
    ("{", "not JSON"),
    ("[1, 2]", "a JSON object"),
    (b"\xff\xfe", "not UTF-8"),
    (b"{" + b" " * 5000 + b"}", "more than 4096"),
    ('{"landmark": "ghost", "bearing_deg": 1, "sigma_bearing_deg": 1}', "not in the config: give its"),
    ('{"landmark": "mast", "bearing_deg": 1, "lat_deg": 1}', "is in the config"),
    ('{"landmark": "mast"}', "bearing_deg: required"),
    ('{"landmark": "mast", "bearing_deg": 400}', r"bearing_deg: 400.0 is outside \[-360.0, 360.0\]"),
    ('{"landmark": "mast", "bearing_deg": 1, "sigma_bearing_deg": 0}', "sigma_bearing_deg"),
    ('{"landmark": "mast", "bearing_deg": 1, "range_m": 10}', "range_m without sigma_range_m"),
    ('{"landmark": "mast", "bearing_deg": 1, "range_m": "far", "sigma_range_m": 1}', "range_m"),
    ('{"landmark": "mast", "bearing_deg": 1, "speed": 3}', "unknown key 'speed'"),
    ('{"landmark": 7, "bearing_deg": 1}', "landmark: required"),
    ('{"landmark": "mast", "bearing_deg": 1, "imu_time_s": -1}', "imu_time_s"),
    # a 400-digit integer ended `companion run` (OverflowError) where any peer could send it
    (f'{{"landmark": "mast", "bearing_deg": 1{"0" * 400}}}', "bearing_deg: expected a number, got an int"),
    (f'{{"landmark": "mast", "bearing_deg": 1, "imu_time_s": 9{"9" * 400}}}', "imu_time_s: expected a num"),
    (f'{{"landmark": "mast", "bearing_deg": 1, "range_m": 1{"0" * 5000}, "sigma_range_m": 1}}', "not JSON"),
])  # fmt: skip
def test_a_bad_sighting_is_one_line_naming_the_key(doc, why):
    with pytest.raises(SightingError, match=why) as exc:
        parse_sighting(doc, [MAST])
    assert "\n" not in str(exc.value)


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(st.sampled_from(["landmark", "bearing_deg", "sigma_bearing_deg", "range_m",
                                        "sigma_range_m", "lat_deg", "lon_deg", "imu_time_s", "x"]),
                       st.none() | st.booleans() | st.floats(allow_nan=True) | st.text(max_size=5)
                       | st.integers(-10**9, 10**9) | st.integers(-10**600, 10**600)
                       | st.lists(st.integers(), max_size=3)
                       | st.dictionaries(st.text(max_size=2), st.integers(), max_size=2),
                       max_size=8))  # fmt: skip
def test_any_document_is_a_sighting_or_one_sighting_error(doc):
    try:
        s = parse_sighting(json.dumps(doc), [MAST])
    except SightingError as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    lm = s.landmark
    assert -360 <= lm.bearing_deg <= 360 and lm.sigma_bearing_deg > 0 and math.isfinite(lm.lat_deg)


# --- the pipeline and replay -------------------------------------------------------------------


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    d = tmp_path_factory.mktemp("sighting")
    truth, base = simulate_rest(d / "rest.tlog")
    return d, truth, base


def _without_landmarks(base: dict) -> tuple[dict, dict]:
    """The sim's config without its landmark, and that landmark as a new one in a sighting."""
    doc = json.loads(json.dumps(base))
    lm = doc.pop("landmark")[0]
    keys = ("bearing_deg", "sigma_bearing_deg", "lat_deg", "lon_deg", "alt_m")
    sighting = {"landmark": "beacon", **{k: lm[k] for k in keys if k in lm}}
    return doc, sighting


def test_replayed_sightings_give_the_fix_of_the_landmark_configured(sim, tmp_path):
    d, truth, base = sim
    doc, s = _without_landmarks(base)
    doc["estimate"] = {"min_rest_s": 10.0}
    rest_s = phase(truth, "stationary")["t_start_s"]
    lines = [{**s, "imu_time_s": rest_s + 12.0},  # during the rest: applied
             {**s, "imu_time_s": phase(truth, "taxi")["t_start_s"] + 1.0}]  # the taxi: refused
    path = tmp_path / "sightings.jsonl"
    path.write_text("".join(json.dumps(x) + "\n" for x in lines))
    cfg = parse_config(doc)
    plain = replay_log(d / "rest.tlog", cfg)
    assert plain.fixes[-1].lon_deg is None  # no landmark: no longitude
    got = replay_log(d / "rest.tlog", cfg, sightings=load_sightings(path, cfg))
    answers = got.summary["sightings"]
    assert [a["outcome"] for a in answers] == ["refused", "applied"]
    assert "not at rest" in answers[0]["reason"]
    configured = replay_log(d / "rest.tlog", parse_config({**doc, "landmark": [
        {"name": "beacon", **{k: v for k, v in s.items() if k != "landmark"}}]}))
    assert_close_nested(got.fixes[-1].to_dict(), configured.fixes[-1].to_dict())
    assert got.fixes[-1].landmarks_used == ["beacon"]


def test_pipeline_solves_again_at_once_and_refuses_while_moving():
    from test_pipeline import NAV, rest_stream

    from companion.config import nav_landmark
    from companion.settings import EstimateSettings, PipelineSettings

    t, w, f = rest_stream(duration_s=40.0)
    p = Pipeline(PipelineSettings(estimate=EstimateSettings(min_rest_s=10.0, update_interval_s=100.0), **NAV))
    half = len(t) // 2
    events = p.feed(ImuBatch(t[:half], w[:half], f[:half]))
    assert p.state == "fixed" and [e for e in events if isinstance(e, FixUpdate)]
    lm = nav_landmark(LandmarkConfig("b", 45.0, 30.0, 10.0, 0.01))
    got, why = p.add_sighting(lm)
    assert why is None
    fixes = [e.fix for e in got if isinstance(e, FixUpdate)]
    assert len(fixes) == 1 and fixes[0].t_end_s <= t[half - 1] and "b" in (fixes[0].landmarks_used or [])
    moving = Pipeline(PipelineSettings(**NAV))
    assert moving.add_sighting(lm) == ([], "the vehicle is not at rest (state waiting): a bearing needs "
                                           "the heading of a rest")


# --- live ------------------------------------------------------------------------------------


def test_companion_sight_prints_the_services_answer_and_a_bad_one_is_refused_at_once(tmp_path):
    zport = free_tcp_port()
    base = ((REPO / "configs" / "navigation_grade.toml").read_text()
            + '\n[[landmark]]\nname = "mast"\nlat_deg = 48.5\nlon_deg = 30.6\nbearing_deg = 23.0\n'
            + 'sigma_bearing_deg = 0.01\n')
    cfg_path = tmp_path / "svc.toml"
    cfg_path.write_text(base + f'\n[mavlink]\nurl = "udpin:127.0.0.1:{free_udp_port()}"\n'
                        + f'\n[zenoh]\nkey_prefix = "test/sight"\nlisten = ["tcp/127.0.0.1:{zport}"]\n'
                        + "accept_sightings = true\n")
    client = tmp_path / "client.toml"
    client.write_text(base + f'\n[zenoh]\nkey_prefix = "test/sight"\nconnect = ["tcp/127.0.0.1:{zport}"]\n')
    svc = subprocess.Popen([sys.executable, "-m", "companion", "run", "--config", str(cfg_path)], cwd=REPO,
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        assert wait_until(lambda: tcp_listening(zport), 15.0)
        cmd = [sys.executable, "-m", "companion", "sight", "--config", str(client), "--landmark", "mast",
               "--bearing", "12.5", "--timeout", "10"]  # fmt: skip
        answer = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=30)
        assert answer.returncode == 1, answer.stderr  # refused: no IMU yet
        (line,) = answer.stdout.splitlines()
        got = json.loads(line)
        assert (got["outcome"], got["reason"], got["bearing_deg"]) == ("refused", "no IMU stream yet", 12.5)
        bad = subprocess.run([*cmd[:-4], "--bearing", "999"], cwd=REPO, capture_output=True, text=True,
                             timeout=30)
        assert bad.returncode == 2 and "bearing_deg" in bad.stderr and bad.stderr.count("\n") == 1
        # A stranger on the network: a 400-digit bearing, then a flood of 300 sightings in about a
        # second, none saying who it is. The service answers, names the sender, and keeps running.
        hostile = _hostile_peer(zport, "test/sight")
        assert svc.poll() is None
        answers = hostile["answers"]
        huge = [a for a in answers if "integer of about 401 digits" in a.get("reason", "")]
        assert huge and huge[0]["sender"] == "unknown" and huge[0]["outcome"] == "refused"
        limited = [a for a in answers if "sightings a second from sender unknown" in a.get("reason", "")]
        assert limited, answers[-3:]
        assert hostile["status"]["service"]["sightings_rate_limited"] >= 250
    finally:
        svc.terminate()
        svc.wait(10)
    assert svc.returncode == 0 and "Traceback" not in svc.stderr.read()


def _hostile_peer(zport: int, prefix: str) -> dict:
    """Put a 400-digit bearing and 300 more sightings on {prefix}/sighting as a plain peer (no
    source info); collect the service's answers from its status."""
    import zenoh

    from companion.service.bus import BusSettings

    settings = BusSettings(key_prefix=prefix, connect=(f"tcp/127.0.0.1:{zport}",))
    seen: dict = {"answers": [], "status": {}}

    def on_status(sample):
        st = json.loads(sample.payload.to_bytes())
        seen["status"] = st
        for a in st.get("sightings", []):
            if a not in seen["answers"]:
                seen["answers"].append(a)

    with zenoh.open(settings.zenoh_config()) as session:
        sub = session.declare_subscriber(settings.status_key, on_status)
        time.sleep(0.5)
        session.put(settings.sighting_key, '{"landmark": "mast", "bearing_deg": 1' + "0" * 400 + "}")
        for k in range(300):
            session.put(settings.sighting_key, json.dumps({"landmark": "mast", "bearing_deg": k % 90}))
            time.sleep(0.003)
        wait_until(lambda: seen["status"].get("service", {}).get("sightings_rate_limited", 0) >= 250, 5.0)
        time.sleep(1.5)
        sub.undeclare()
    return seen


@pytest.mark.e2e
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_a_live_sighting_moves_the_fix_at_once_and_replays_the_same(sim, tmp_path, autopilot):
    """Through a 3 % lossy radio: the operator sights the beacon once the first fix is out; the
    service answers on its status and publishes a fix with the longitude at once; its recording
    replayed with the sighting at the IMU time it was applied gives the same final fix."""
    d, _, base = sim
    doc, s = _without_landmarks(base)
    zport = free_tcp_port()
    prefix = f"test/live-sight-{autopilot}"
    received = tmp_path / "received.tlog"
    configs = []

    def make_config(port: int):
        configs.append(live_config(doc, port, inject={"mode": "origin+home"},
                                   service={"record_tlog": str(received)},
                                   zenoh={"enabled": True, "key_prefix": prefix, "multicast_scouting": False,
                                          "listen": [f"tcp/127.0.0.1:{zport}"], "accept_sightings": True}))
        return configs[-1]

    events: list = []
    printed = io.StringIO()
    codes: list[int] = []

    def send_when_fixed() -> None:
        fixed = lambda: any(isinstance(e, StateChanged) and e.state == "fixed" for e in list(events))  # noqa: E731
        if wait_until(fixed, 30.0):
            client = BusSettings(key_prefix=prefix, connect=(f"tcp/127.0.0.1:{zport}",))
            codes.append(sight(client, s, timeout_s=10.0, out=printed))

    sender = threading.Thread(target=send_when_fixed)
    relay = {"drop": 0.03, "repeat": 0.01, "delay": 0.01, "seed": 3}
    extra = ("--autopilot", autopilot) + (("--ekf2-imu-ctrl", "6") if autopilot == "px4" else ())
    try:
        _, rc = run_live(d / "rest.tlog", make_config, *extra, relay=relay, speed=5.0, on_start=sender.start,
                         events=events)
    finally:
        sender.join(30.0)
    assert rc == 0 and codes == [0], printed.getvalue()
    answer = json.loads(printed.getvalue())
    assert answer["outcome"] == "applied" and answer["landmark"] == "beacon"
    # companion sight's Zenoh id, as its publisher said: 128 bits in hex, without leading zeros
    # (31 digits for one id in 16)
    assert re.fullmatch(r"[0-9a-f]{1,32}", answer["sender"]), answer["sender"]
    fixes = [e for e in events if isinstance(e, FixUpdate)]
    k = next(i for i, e in enumerate(fixes) if e.fix.lon_deg is not None)
    assert k > 0 and fixes[k - 1].fix.lon_deg is None  # the sighting gave the longitude, at once:
    assert fixes[k].fix.landmarks_used == ["beacon"] and fixes[k].fix.t_end_s <= answer["imu_time_s"]
    live_final = [e.fix for e in fixes if e.final][-1]
    path = tmp_path / "applied.jsonl"
    replayed = {k: v for k, v in answer.items() if k not in ("outcome", "reason", "id")}
    path.write_text(json.dumps(replayed) + "\n")
    cfg = configs[0]
    again = replay_log(received, cfg, sightings=load_sightings(path, cfg))
    assert again.summary["sightings"][0]["outcome"] == "applied"
    assert_close_nested(again.fixes[-1].to_dict(), live_final.to_dict())
