"""`companion run` behind a lossy radio: a loopback UDP relay between the emulated autopilot and the
service drops 0, 3 or 10 % of the datagrams each way, repeats 1 % and delays 1 % behind the next.

Checked against the simulator's truth and what the vehicle received: origin and home confirmed,
GPS_INPUT only at rest and none with an IMU time more than 1 s after the drive-off, the fix on
Zenoh; the time to a confirmed origin is printed (the README quotes it).
"""

from __future__ import annotations

import contextlib

import pytest
from helpers_live import live_config, phase, run_live, simulate_rest
from helpers_net import free_tcp_port, read_record, tcp_listening, wait_until, zenoh_subscriber

from companion.pipeline import MotionStarted
from companion.service.inject import InjectEvent

pytestmark = pytest.mark.e2e

PREFIX = "test/lossy"
LOSSES = (0.0, 0.03, 0.10)


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    d = tmp_path_factory.mktemp("lossy_live")
    truth, base = simulate_rest(d / "rest.tlog")
    return d, truth, base


@pytest.mark.parametrize("drop", LOSSES)
def test_a_lossy_radio_still_gets_origin_home_and_gps_input_only_at_rest(sim, drop):
    d, truth, base = sim
    zport = free_tcp_port()
    record = d / f"vehicle-{drop}.jsonl"

    def make_config(port: int):
        zenoh = {"enabled": True, "key_prefix": PREFIX, "mode": "peer", "multicast_scouting": False,
                 "listen": [f"tcp/127.0.0.1:{zport}"]}  # fmt: skip
        # max_sigma_m 20 km: this 30 s rest's 1-sigma hovers at 5 km, and an origin sent at a valid
        # fix whose answer the radio lost was not sent again while the next fixes were invalid
        return live_config(base, port, inject={"mode": "origin+home+gps_input", "max_sigma_m": 20000.0},
                           zenoh=zenoh)

    relay = {"drop": drop, "repeat": 0.01, "delay": 0.01, "seed": 7}
    with contextlib.ExitStack() as stack:
        subscribed: list[list[dict]] = []

        def subscribe():  # once the service listens (it opens Zenoh in the background)
            assert wait_until(lambda: tcp_listening(zport), 10.0)
            subscribed.append(stack.enter_context(zenoh_subscriber(zport, PREFIX)))

        # 10x: a command and its answer through a busy machine take less wall time than a retry
        events, rc = run_live(d / "rest.tlog", make_config, "--record", str(record), relay=relay,
                              on_start=subscribe, speed=10.0)  # fmt: skip
        got = subscribed[0]
        wait_until(lambda: any(p.get("type") == "fix" for p in got), 5.0)
    assert rc == 0
    outcomes = [(e.action, e.outcome) for e in events if isinstance(e, InjectEvent)]
    assert ("origin", "confirmed") in outcomes and ("home", "confirmed") in outcomes, outcomes
    confirmed_s = next(e.time_s for e in events if isinstance(e, InjectEvent)
                       and (e.action, e.outcome) == ("origin", "confirmed"))  # fmt: skip
    rest_s, drive_off_s = phase(truth, "stationary")["t_start_s"], phase(truth, "drive_off")["t_start_s"]
    print(f"loss {drop:.0%}: origin confirmed {confirmed_s - rest_s:.1f} s of IMU time after the rest began")
    gps = [r["fields"]["time_usec"] * 1e-6 for r in read_record(record)
           if r["type"] == "GPS_INPUT" and (r["sysid"], r["compid"]) == (1, 191)]  # fmt: skip
    assert gps and min(gps) >= rest_s and max(gps) <= drive_off_s + 1.0
    motions = [e.t_s for e in events if isinstance(e, MotionStarted) and e.t_s > rest_s]
    assert motions and drive_off_s <= motions[0] <= drive_off_s + 1.0
    fixes = [p for p in got if p.get("type") == "fix"]
    assert fixes and fixes[-1]["valid"]


def _is_origin_command(datagram: bytes) -> bool:
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    try:
        msgs = mavlink2.MAVLink(None).parse_buffer(datagram) or []
    except Exception:  # not MAVLink: not the trigger
        return False
    return any(m.get_type() == "COMMAND_INT" and m.command == 611 for m in msgs)


def test_a_command_lost_as_the_link_fades_is_sent_again_with_the_same_fix(sim):
    """Issue: the link paused for 2 s exactly when the origin command left; the command was lost,
    then "fix predates the last motion" and the valid fix was never sent. Here the relay goes dead
    both ways for 0.3 s wall (3 s of IMU at 10x) as the first MAV_CMD_DO_SET_GLOBAL_ORIGIN passes;
    no refined fix follows (update_interval_s 3600), so only a retry of the same fix can set it."""
    from sitl_replay.relay import Blackout

    d, truth, base = sim

    def make_config(port: int):
        return live_config(base, port, inject={"mode": "origin+home"},
                           estimate={"min_rest_s": 16.0, "update_interval_s": 3600.0})

    relay = {"drop": 0.0, "repeat": 0.0, "delay": 0.0, "blackout": Blackout(_is_origin_command, 0.3)}
    events, rc = run_live(d / "rest.tlog", make_config, relay=relay, speed=10.0)
    assert rc == 0
    inject = [e for e in events if isinstance(e, InjectEvent) and e.action == "origin"]
    sent = [e for e in inject if e.outcome in ("sent", "retry")]
    confirmed = [e for e in inject if e.outcome == "confirmed"]
    assert len(sent) >= 2 and confirmed, [(e.outcome, e.reason) for e in inject]
    assert sent[1].reason.split(" (")[0] == sent[0].reason.split(" (")[0]  # the same position again
    assert not any(e.reason == "fix predates the last motion" for e in inject)
    assert confirmed[0].time_s < phase(truth, "drive_off")["t_start_s"]
