"""Command line of sitl_replay: `sitl-replay simulate` writes a simulated tlog and its truth JSON.

`sitl-replay stream` is a slot filled by sitl_replay.emulator (see _stream_parser below).
`sitl-replay degrade` damages a tlog (sitl_replay.degrade); `sitl-replay relay` is a lossy UDP relay
on loopback (sitl_replay.relay).

The bundled sample (sitl_replay/data/sample_nav.tlog, sample_nav.truth.json, configs/sample.toml)
is regenerated, byte for byte, from the repository root by SAMPLE_COMMAND:

    sitl-replay simulate --out sitl_replay/data/sample_nav.tlog --lat 48.45 --lon 30.52 --alt 150
        --heading 37 --roll 1.5 --pitch -2 --grade navigation --message HIGHRES_IMU --rate 50
        --duration 600 --taxi 20 --drive-off 10 --seed 7 --config-out configs/sample.toml
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from sitl_replay.grades import GRADES, grade, parameter_fields
from sitl_replay.imu import Temperature, Vibration, simulate
from sitl_replay.messages import (
    DEFAULT_START_EPOCH_USEC,
    IMU_MESSAGES,
    VEHICLES,
    MessageOptions,
)
from sitl_replay.scenario import Scenario
from sitl_replay.tlog import truth_path_for, write_tlog

PROG = "sitl-replay"
SAMPLE_ARGS = (
    "simulate", "--out", "sitl_replay/data/sample_nav.tlog",
    "--lat", "48.45", "--lon", "30.52", "--alt", "150",
    "--heading", "37", "--roll", "1.5", "--pitch", "-2",
    "--grade", "navigation", "--message", "HIGHRES_IMU", "--rate", "50",
    "--duration", "600", "--taxi", "20", "--drive-off", "10", "--seed", "7",
    "--config-out", "configs/sample.toml",
)  # fmt: skip
SAMPLE_COMMAND = " ".join((PROG, *SAMPLE_ARGS))
# Options whose values are output paths: the truth records only their file names, so that the
# same command writes the same bytes into any directory.
_PATH_OPTIONS = ("--out", "--truth", "--config-out")
# Grade parameters with a short alias on the command line.
_ALIASES = {"gyro_arw_deg_rth": "--arw-deg-rth", "accel_vrw_m_s_rth": "--vrw-m-s-rth"}
DEG = math.pi / 180.0


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line on stderr and exit code 2 (no usage dump)."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def _float_list(text: str) -> list[float]:
    try:
        values = [float(x) for x in text.replace(" ", "").split(",") if x]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers separated by commas, got {text!r}") from None
    if not values or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected finite numbers, got {text!r}")
    return values


def _axes(values: list[float], label: str) -> tuple[float, float, float]:
    if len(values) == 1:
        return (values[0],) * 3
    if len(values) == 3:
        return tuple(values)  # type: ignore[return-value]
    raise ValueError(f"{label} takes one value or three (x,y,z), got {len(values)}")


def _simulate_parser(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="simulate an IMU (Earth rate included) and write X.tlog + X.truth.json",
        description="Simulate a vehicle at rest (and optionally moving) seen by an IMU of a given "
        "grade, and write the telemetry log an ArduPilot autopilot would produce.",
        epilog=f"Regenerate the bundled sample from the repository root with:\n  {SAMPLE_COMMAND}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", required=True, help="output tlog path (X.tlog)")
    p.add_argument("--truth", help="truth JSON path (default: X.truth.json beside --out)")
    g = p.add_argument_group("scenario")
    g.add_argument("--lat", type=float, default=48.45, help="geodetic latitude, deg")
    g.add_argument("--lon", type=float, default=30.52, help="longitude, deg")
    g.add_argument("--alt", type=float, default=150.0, help="height, m")
    g.add_argument("--heading", type=float, default=37.0, help="true heading at rest, deg")
    g.add_argument("--roll", type=float, default=0.0, help="roll at rest, deg")
    g.add_argument("--pitch", type=float, default=0.0, help="pitch at rest, deg")
    g.add_argument(
        "--duration",
        type=float,
        default=300.0,
        help="total stationary time, s (split equally between the periods)",
    )
    g.add_argument(
        "--turn",
        type=_float_list,
        action="append",
        default=[],
        metavar="DEG[,DEG..]",
        help="yaw turn between stationary periods, deg (repeatable or a list)",
    )
    g.add_argument("--turn-duration", type=float, default=10.0, help="duration of each turn, s")
    g.add_argument(
        "--taxi",
        type=float,
        default=0.0,
        metavar="SECONDS",
        help="leading motion: accelerate, drive, turn, stop (0 = none)",
    )
    g.add_argument("--taxi-speed", type=float, default=3.0, help="taxi cruise speed, m/s")
    g.add_argument("--taxi-turn", type=float, default=90.0, help="heading change during taxi, deg")
    g.add_argument(
        "--drive-off",
        type=float,
        default=0.0,
        metavar="SECONDS",
        help="trailing motion: accelerate away along the heading (0 = none)",
    )
    g.add_argument("--drive-off-speed", type=float, default=3.0, help="drive-off speed, m/s")
    g.add_argument(
        "--boot",
        type=float,
        default=10.0,
        metavar="SECONDS",
        help="time from autopilot boot (at rest) to the log start, s",
    )
    s = p.add_argument_group("sensor")
    s.add_argument("--grade", default="navigation", choices=sorted(GRADES), help="IMU grade preset")
    for f in parameter_fields():
        names = ["--" + f.name.replace("_", "-")]
        if f.name in _ALIASES:
            names.append(_ALIASES[f.name])
        s.add_argument(*names, dest=f.name, type=float, default=None, help=f"override: {f.metadata['help']}")
    s.add_argument("--rate", type=float, default=50.0, help="IMU sample and message rate, Hz")
    s.add_argument("--seed", type=int, default=0, help="random seed (same seed, same bytes)")
    s.add_argument("--vibration", type=float, metavar="HZ", help="engine/rotor vibration frequency")
    s.add_argument(
        "--vibration-accel",
        type=_float_list,
        default=[0.5],
        metavar="M_S2[,..]",
        help="linear vibration amplitude (one value or x,y,z), m/s^2",
    )
    s.add_argument(
        "--vibration-gyro-deg-s",
        type=_float_list,
        default=[0.3],
        metavar="DEG_S[,..]",
        help="angular vibration amplitude (one value or x,y,z), deg/s",
    )
    s.add_argument(
        "--vibration-harmonics",
        type=_float_list,
        default=[1.0],
        metavar="A1,A2,..",
        help="relative amplitudes of the fundamental and its harmonics",
    )
    s.add_argument("--temperature", type=float, default=35.0, help="sensor temperature, degC")
    s.add_argument("--temperature-start", type=float, help="warm-up start temperature, degC")
    s.add_argument("--temperature-tau", type=float, default=300.0, help="warm-up time constant, s")
    s.add_argument(
        "--temperature-ref",
        type=float,
        help="temperature of the turn-on biases, degC (default --temperature)",
    )
    m = p.add_argument_group("messages")
    m.add_argument("--message", default="HIGHRES_IMU", type=str.upper, choices=IMU_MESSAGES)
    m.add_argument(
        "--gyro-cal",
        action="store_true",
        help="emulate ArduPilot's boot gyro calibration (INS_GYR_CAL=1): offsets "
        "averaged at boot are subtracted from every reading, Earth rate included",
    )
    m.add_argument("--vehicle", default="copter", choices=sorted(VEHICLES))
    m.add_argument(
        "--start-epoch",
        type=float,
        default=DEFAULT_START_EPOCH_USEC / 1e6,
        help="tlog wall-clock time of the first logged sample, Unix s",
    )
    m.add_argument("--mavlink-version", type=int, default=2, choices=(1, 2))
    m.add_argument(
        "--autopilot",
        default="ardupilot",
        choices=("ardupilot", "px4"),
        help="whose messages to write: px4 = HEARTBEAT autopilot 12, HIGHRES_IMU only, PARAM_VALUE "
        "EKF2_IMU_CTRL, gyro minus EKF2's simulated bias estimate while its bit 0 is set",
    )
    m.add_argument(
        "--ekf2-imu-ctrl",
        type=int,
        metavar="N",
        help="with --autopilot px4: the EKF2_IMU_CTRL bitmask (default 7; bit 0 = gyro bias estimation)",
    )
    c = p.add_argument_group("companion config")
    c.add_argument("--config-out", help="also write a companion config TOML with a landmark")
    c.add_argument("--landmark-distance-m", type=float, default=8000.0)
    c.add_argument(
        "--landmark-azimuth-deg",
        type=float,
        default=60.0,
        help="geodesic azimuth from the vehicle to the landmark, deg",
    )
    c.add_argument("--landmark-alt-m", type=float, help="landmark height, m (default alt + 30)")
    c.add_argument("--sigma-bearing-deg", type=float, default=0.01)
    p.set_defaults(func=_run_simulate)


def _stream_parser(sub) -> None:
    """`sitl-replay stream ...`: the slot for sitl_replay.emulator (another engineer's module).

    Contract: sitl_replay.emulator.main(argv: list[str]) -> int parses its own arguments
    (everything after `stream`). main() below hands them over before argparse sees them, and
    imports the module only then, so `simulate` never pays for it. This subparser exists so that
    `sitl-replay --help` lists the command.
    """
    sub.add_parser(
        "stream",
        add_help=False,
        help="emulate an ArduPilot autopilot: replay a tlog over a MAVLink link (sitl-replay stream --help)",
    )


def _run_stream(argv: Sequence[str]) -> int:
    try:
        emulator = importlib.import_module("sitl_replay.emulator")
    except ModuleNotFoundError as exc:
        if exc.name != "sitl_replay.emulator":
            raise
        print(f"{PROG}: error: 'stream' needs sitl_replay.emulator, which is not installed", file=sys.stderr)
        return 2
    return int(emulator.main(list(argv)))


def _fault_options(p: argparse.ArgumentParser, repeat: float | None) -> None:
    """Options degrade and relay share."""
    p.add_argument("--repeat", type=float, default=repeat, metavar="F", help="probability of sending twice")
    p.add_argument("--burst-loss", type=float, metavar="F", help="Gilbert-Elliott loss: mean lost share")
    p.add_argument("--burst-len", type=float, metavar="N", help="Gilbert-Elliott loss: mean burst length")
    p.add_argument("--seed", type=int, default=0, help="random seed (same seed, same result)")


def _bursty(args: argparse.Namespace) -> tuple[float, float] | None:
    if (args.burst_loss is None) != (args.burst_len is None):
        raise ValueError("--burst-loss and --burst-len go together")
    return None if args.burst_loss is None else (args.burst_loss, args.burst_len)


def _degrade_parser(sub) -> None:
    p = sub.add_parser(
        "degrade",
        help="damage a tlog as a lossy link would (loss, repeats, swaps, bit flips, wild IMU stamps)",
        description="Apply seeded link faults to IN.tlog and write OUT.tlog; print a one-line JSON report. "
        "Drops, repeats, swaps and wild stamps touch IMU frames only; flips hit any byte.",
        epilog="Steps run in this order: outage, burst loss, drop, repeat, swap, wild, flip.",
    )
    p.add_argument("input", metavar="IN.tlog")
    p.add_argument("output", metavar="OUT.tlog")
    p.add_argument("--drop", type=float, metavar="F", help="drop each IMU frame with probability F")
    p.add_argument(
        "--outage",
        type=float,
        nargs=2,
        metavar=("START_S", "DURATION_S"),
        help="drop IMU frames stamped in [first stamp + START_S, + DURATION_S) (tlog time)",
    )
    p.add_argument("--swap", type=float, metavar="F", help="probability that neighbouring IMU frames swap")
    p.add_argument("--flip", type=float, metavar="F", help="flip one bit in this share of the file's bytes")
    p.add_argument("--wild", type=int, metavar="N", help="re-stamp N IMU frames' own time wildly (valid CRC)")
    _fault_options(p, None)
    p.set_defaults(func=_run_degrade)


def _run_degrade(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from sitl_replay.degrade import degrade

    spec: list[tuple[str, dict]] = []
    if args.outage is not None:
        spec.append(("drop_outage", {"start_s": args.outage[0], "duration_s": args.outage[1]}))
    bursty = _bursty(args)
    if bursty is not None:
        spec.append(("drop_bursty", {"mean_loss": bursty[0], "mean_burst": bursty[1]}))
    for option, step in (("drop", "drop_random"), ("repeat", "repeat_frames"), ("swap", "swap_adjacent")):
        if getattr(args, option) is not None:
            spec.append((step, {"fraction": getattr(args, option)}))
    if args.wild is not None:
        spec.append(("restamp_wild", {"count_or_fraction": args.wild}))
    if args.flip is not None:
        spec.append(("flip_bytes", {"fraction": args.flip}))
    data = Path(args.input).read_bytes()
    out, report = degrade(data, spec, args.seed)
    Path(args.output).write_bytes(out)
    print(json.dumps(report, separators=(",", ":")))
    return 0


def _relay_parser(sub) -> None:
    p = sub.add_parser(
        "relay",
        help="lossy UDP relay on 127.0.0.1 between a vehicle side and a service, both directions",
        description="Forward datagrams from 127.0.0.1:LISTEN to 127.0.0.1:FORWARD and the replies back "
        "to the last sender, with seeded faults; on SIGINT/SIGTERM or after --duration print the "
        "counters per direction as one JSON line.",
    )
    p.add_argument("--listen", type=int, required=True, metavar="PORT", help="vehicle-side port to bind")
    p.add_argument("--forward", type=int, required=True, metavar="PORT", help="service port to send to")
    p.add_argument("--drop", type=float, default=0.03, metavar="F", help="loss probability per datagram")
    p.add_argument("--delay", type=float, default=0.01, metavar="F", help="held to go after the next one")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: on a signal)")
    _fault_options(p, 0.01)
    p.set_defaults(func=_run_relay)


def _run_relay(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from sitl_replay.relay import LossyRelay

    stop = threading.Event()
    relay = LossyRelay(
        ("127.0.0.1", args.listen),
        ("127.0.0.1", args.forward),
        drop=args.drop,
        repeat=args.repeat,
        delay=args.delay,
        seed=args.seed,
        bursty=_bursty(args),
    )
    handled = (signal.SIGINT, signal.SIGTERM)
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in handled}
    try:
        with relay:
            host, port = relay.listen_address
            print(f"relay {host}:{port} <-> 127.0.0.1:{args.forward}", file=sys.stderr, flush=True)
            end_s = math.inf if args.duration is None else time.monotonic() + args.duration
            while not stop.is_set() and time.monotonic() < end_s:
                stop.wait(min(0.1, max(0.0, end_s - time.monotonic())))
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    print(json.dumps(relay.counters(), separators=(",", ":")), flush=True)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _simulate_parser(sub)
    _stream_parser(sub)
    _degrade_parser(sub)
    _relay_parser(sub)
    return parser


def _recorded_command(argv: Sequence[str]) -> str:
    """The command line with output paths reduced to file names (reproducible in any directory)."""
    out = [PROG]
    items = list(argv)
    i = 0
    while i < len(items):
        tok = items[i]
        key, eq, value = tok.partition("=")
        if key in _PATH_OPTIONS and eq:
            out.append(f"{key}={Path(value).name}")
        elif tok in _PATH_OPTIONS and i + 1 < len(items):
            out += [tok, Path(items[i + 1]).name]
            i += 1
        else:
            out.append(tok)
        i += 1
    return " ".join(out)


def _fmt(value: float) -> str:
    return repr(float(value))


def sample_config_toml(
    *,
    lat_deg: float,
    lon_deg: float,
    alt_m: float,
    heading_deg: float,
    message: str,
    gyro_bias_deg_h: float,
    accel_bias_mg: float,
    gyro_bias_instability_deg_h: float,
    gyro_scale_ppm: float,
    accel_scale_ppm: float,
    landmark_distance_m: float,
    landmark_azimuth_deg: float,
    landmark_alt_m: float,
    sigma_bearing_deg: float,
    command: str,
) -> str:
    """Companion config (the schema of configs/default.toml) for a simulated log, with one landmark.

    The landmark sits landmark_distance_m along the WGS84 geodesic at landmark_azimuth_deg
    (geographiclib Geodesic.WGS84.Direct); its bearing_deg is that azimuth minus the true
    heading, clockwise, 0..360 - what a sighting from the vehicle would measure.
    """
    from geographiclib.geodesic import Geodesic

    if not (math.isfinite(landmark_distance_m) and 1.0 <= landmark_distance_m <= 2e6):
        raise ValueError(f"landmark distance must be in [1, 2e6] m, got {landmark_distance_m}")
    if not (math.isfinite(sigma_bearing_deg) and sigma_bearing_deg > 0):
        raise ValueError(f"sigma_bearing_deg must be > 0, got {sigma_bearing_deg}")
    if not math.isfinite(landmark_azimuth_deg) or not math.isfinite(landmark_alt_m):
        raise ValueError("landmark azimuth and altitude must be finite")
    d = Geodesic.WGS84.Direct(lat_deg, lon_deg, landmark_azimuth_deg, landmark_distance_m)
    bearing = (landmark_azimuth_deg - heading_deg) % 360.0
    return "\n".join(
        [
            f"# Generated by: {command}",
            "# Landmark: geodesic Direct from the true position; bearing = azimuth - true heading.",
            "",
            "[imu]",
            f'message = "{message}"',
            f"gyro_bias_deg_h = {_fmt(gyro_bias_deg_h)}",
            f"accel_bias_mg = {_fmt(accel_bias_mg)}",
            f"gyro_bias_instability_deg_h = {_fmt(gyro_bias_instability_deg_h)}",
            f"gyro_scale_ppm = {_fmt(gyro_scale_ppm)}",
            f"accel_scale_ppm = {_fmt(accel_scale_ppm)}",
            "",
            "[[landmark]]",
            'name = "mast"',
            f"lat_deg = {_fmt(d['lat2'])}",
            f"lon_deg = {_fmt(d['lon2'])}",
            f"alt_m = {_fmt(landmark_alt_m)}",
            f"bearing_deg = {_fmt(bearing)}",
            f"sigma_bearing_deg = {_fmt(sigma_bearing_deg)}",
            "",
            "[vehicle]",
            f"alt_m = {_fmt(alt_m)}",
            "",
            "[mavlink]",
            'url = "udpin:127.0.0.1:14550"',
            "",
            "[inject]",
            'mode = "origin+home"',
            "max_sigma_m = 5000.0",
            "",
            "[zenoh]",
            'key_prefix = "companion/vehicle1"',
            'mode = "peer"',
            "connect = []",
            "listen = []",
            "",
        ]
    )


def _run_simulate(args: argparse.Namespace, argv: Sequence[str]) -> int:
    turns = tuple(a for group in args.turn for a in group)
    scenario = Scenario(
        lat_deg=args.lat,
        lon_deg=args.lon,
        alt_m=args.alt,
        heading_deg=args.heading,
        roll_deg=args.roll,
        pitch_deg=args.pitch,
        stationary_s=args.duration,
        turns_deg=turns,
        turn_duration_s=args.turn_duration,
        taxi_s=args.taxi,
        taxi_speed_m_s=args.taxi_speed,
        taxi_turn_deg=args.taxi_turn,
        drive_off_s=args.drive_off,
        drive_off_speed_m_s=args.drive_off_speed,
        boot_s=args.boot,
    )
    overrides = {f.name: getattr(args, f.name) for f in parameter_fields()}
    imu = grade(args.grade, **{k: v for k, v in overrides.items() if v is not None})
    vibration = None
    if args.vibration is not None:
        vibration = Vibration(
            frequency_hz=args.vibration,
            accel_amplitude_m_s2=_axes(args.vibration_accel, "--vibration-accel"),
            gyro_amplitude_rad_s=tuple(
                v * DEG for v in _axes(args.vibration_gyro_deg_s, "--vibration-gyro-deg-s")
            ),
            harmonics=tuple(args.vibration_harmonics),
        )
    final_c = args.temperature
    temperature = Temperature(
        start_c=final_c if args.temperature_start is None else args.temperature_start,
        final_c=final_c,
        tau_s=args.temperature_tau,
        reference_c=final_c if args.temperature_ref is None else args.temperature_ref,
    )
    if args.ekf2_imu_ctrl is not None and args.autopilot != "px4":
        raise ValueError("--ekf2-imu-ctrl is a PX4 parameter: it needs --autopilot px4")
    if not (math.isfinite(args.start_epoch) and 0 <= args.start_epoch < 4e9):
        raise ValueError(f"--start-epoch must be Unix seconds in [0, 4e9), got {args.start_epoch}")
    options = MessageOptions(
        message=args.message,
        gyro_cal=args.gyro_cal,
        vehicle=args.vehicle,
        start_epoch_usec=round(args.start_epoch * 1e6),
        mavlink_version=args.mavlink_version,
        autopilot=args.autopilot,
        **({} if args.ekf2_imu_ctrl is None else {"ekf2_imu_ctrl": args.ekf2_imu_ctrl}),
    )
    command = _recorded_command(argv)
    config_text = None
    if args.config_out:
        config_text = sample_config_toml(
            lat_deg=scenario.lat_deg,
            lon_deg=scenario.lon_deg,
            alt_m=scenario.alt_m,
            heading_deg=scenario.heading_deg,
            message=options.message,
            gyro_bias_deg_h=imu.gyro_bias_deg_h,
            accel_bias_mg=imu.accel_bias_mg,
            gyro_bias_instability_deg_h=imu.gyro_bias_instability_deg_h,
            gyro_scale_ppm=imu.gyro_scale_ppm,
            accel_scale_ppm=imu.accel_scale_ppm,
            landmark_distance_m=args.landmark_distance_m,
            landmark_azimuth_deg=args.landmark_azimuth_deg,
            landmark_alt_m=(scenario.alt_m + 30.0 if args.landmark_alt_m is None else args.landmark_alt_m),
            sigma_bearing_deg=args.sigma_bearing_deg,
            command=command,
        )
    sim = simulate(scenario, imu, args.rate, args.seed, vibration=vibration, temperature=temperature)
    truth_path = Path(args.truth) if args.truth else truth_path_for(args.out)
    truth = write_tlog(args.out, sim, options, truth_path=truth_path, command=command)
    if config_text is not None:
        Path(args.config_out).write_text(config_text, encoding="utf-8")
    size = os.path.getsize(args.out)
    segs = len(truth["stationary_segments"])
    print(
        f"wrote {args.out} ({size} bytes, {sim.t_s.shape[0]} {options.message} samples, "
        f"{segs} stationary segment(s)) and {truth_path}"
        + (f" and {args.config_out}" if config_text is not None else "")
    )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `sitl-replay` console script; returns the process exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "stream":
        return _run_stream(argv[1:])
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error (2), already printed
        return exc.code if isinstance(exc.code, int) else 2
    try:
        return int(args.func(args, argv))
    except ValueError as exc:  # bad values that argparse cannot see (ranges, combinations)
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"{PROG}: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 1
