"""The scripted PX4-like peer against the real PX4 it stands for: the GCS-link capture of PX4's
SIH quadrotor (../shared/px4-captures/px4_sih_gcs.tlog) replayed into it.

The client's own frames of the capture's offboard phases (attitude targets with thrust, the
OFFBOARD switch, ±6° roll steps, the z-only position target followed by thrust-ignored attitude
targets, the offboard loss) are sent to the peer at the capture's pace (compressed by the
peer's speed factor, so simulated time matches), and what the peer does is held against what
PX4 did. The client's frames of those phases and the capture's phase starts are cut into
tests/data (tests/data/README.md says how), so every clone runs it; ``PX4_CAPTURES`` names a
folder with the whole capture to replay from instead.
"""

from __future__ import annotations

import json
import math
import os
import socket
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from autopilot.testing.px4_gcs_peer import MODE_LOITER, MODE_OFFBOARD, MODE_POSCTL, Px4Peer, load_px4_params

DATA = Path(__file__).resolve().parents[1] / "data"
if "PX4_CAPTURES" in os.environ:
    TLOG = Path(os.environ["PX4_CAPTURES"]) / "px4_sih_gcs.tlog"
    EVENTS = Path(os.environ["PX4_CAPTURES"]) / "px4_sih_gcs.events.jsonl"
else:
    TLOG = DATA / "px4_sih_gcs_client_offboard.tlog"     # the capture's client, these phases
    EVENTS = DATA / "px4_sih_gcs_phases.jsonl"           # the capture's phase starts
SPEED = 4.0
FIRST_PHASE, LAST_PHASE = "offboard_prestream", "loiter_after_offboard_loss"


def _phases() -> dict[str, float]:
    starts = {}
    for line in EVENTS.read_text().splitlines():
        event = json.loads(line)
        if event.get("event") == "start":
            starts[event["phase"]] = event["t"]
    return starts


def _client_frames(start_t: float, end_t: float) -> list[tuple[float, bytes]]:
    """(wall time, raw frame) of every frame the capture's client sent in [start, end)."""
    log = mavutil.mavlink_connection(str(TLOG), dialect="common")
    out = []
    while True:
        msg = log.recv_match()
        if msg is None:
            break
        if msg.get_srcSystem() == 255 and start_t <= msg._timestamp < end_t:
            out.append((msg._timestamp, bytes(msg.get_msgbuf())))
    return out


def test_the_peers_params_are_the_captures():
    """Every param the peer serves has PX4's type and default as the capture listed them;
    INT32 ones go out bytewise (MC_AT_EN = 1 is 1.4e-45 as a float)."""
    params = load_px4_params()
    assert params["MC_ROLLRATE_P"] == (9, pytest.approx(0.15))
    assert params["MC_YAWRATE_D"] == (9, 0.0) and params["MPC_Z_VEL_D_ACC"] == (9, 0.0)
    assert params["MC_AT_EN"] == (6, 1)
    int32 = sorted(n for n, (t, _) in params.items() if n.startswith("MC_") and t == 6)
    assert int32 == ["MC_AIRMODE", "MC_AT_APPLY", "MC_AT_EN", "MC_AT_START", "MC_BAT_SCALE_EN",
                     "MC_ORBIT_YAW_MOD", "MC_SLOW_MAP_HVEL", "MC_SLOW_MAP_VVEL", "MC_SLOW_MAP_YAWR"]


def test_the_peer_flies_the_captures_offboard_phases_as_px4_did():
    starts = _phases()
    t0, t_end = starts[FIRST_PHASE], starts[LAST_PHASE] + 0.5
    frames = _client_frames(t0, t_end)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    parser = mavlink.MAVLink(None)
    received: list[tuple[float, object]] = []       # (capture time, message)
    with Px4Peer(sock.getsockname()[1], speed_factor=SPEED) as peer:
        # the capture's client frames are replayed on the peer's simulated clock (its t_us), and
        # what comes back is stamped with it: a loaded machine slows the peer, not the replay's
        # timing as the peer sees it
        start_us = peer.t_us
        peer.mark()
        altitude_at = {}

        def capture_time() -> float:
            return t0 + (peer.t_us - start_us) * 1e-6

        for t, frame in frames:
            while True:                              # keep reading while waiting to send
                try:
                    data = sock.recv(65535)
                    now = capture_time()
                    received += [(now, m) for m in parser.parse_buffer(data) or []]
                    continue
                except BlockingIOError:
                    pass
                if capture_time() >= t:
                    break
                time.sleep(0.0005)      # (a poll: the condition is the peer's simulated time)
            for name, when in starts.items():
                if name not in altitude_at and when <= t:
                    altitude_at[name] = peer.altitude_m
            sock.sendto(frame, ("127.0.0.1", peer.port))
        modes = list(peer.record.modes)
        failsafes = peer.record.failsafes
    sock.close()

    def window(first: str, last: str) -> list:
        return [m for t, m in received if starts[first] <= t < starts[last]]

    acks = [m for _, m in received if m.get_type() == "COMMAND_ACK" and m.command == 176]
    assert [a.result for a in acks] == [0, 0, 0, 0]        # OFFBOARD, LOITER, OFFBOARD, LOITER
    assert modes == [MODE_OFFBOARD, MODE_LOITER, MODE_OFFBOARD, MODE_POSCTL, MODE_LOITER]
    assert failsafes == 1                                  # "Failsafe activated", POSCTL
    # ±6° roll steps: PX4 overshot to −7.18° … +7.34°
    rolls = [math.degrees(m.roll) for m in window("offboard_attitude_with_thrust",
                                                  "thrust_ignore_after_z_position_target")
             if m.get_type() == "ATTITUDE"]
    assert 6.5 < max(rolls) < 8.5 and -8.5 < min(rolls) < -6.5
    # in OFFBOARD ATTITUDE_TARGET comes at the client's set-point rate (PX4: 48.5 Hz), not 250
    targets = [m for m in window("offboard_attitude_with_thrust",
                                 "thrust_ignore_after_z_position_target")
               if m.get_type() == "ATTITUDE_TARGET"]
    span_s = (targets[-1].time_boot_ms - targets[0].time_boot_ms) * 1e-3
    assert 40.0 < (len(targets) - 1) / span_s < 56.0
    # the z-only position target then thrust-ignored attitude targets: thrust 0 echoed (PX4:
    # all 19), and the vehicle falls (PX4: 1.13 m lost, 3.28 m/s at worst)
    ignored = [m.thrust for m in window("thrust_ignore_after_z_position_target",
                                        "resume_attitude_with_thrust")
               if m.get_type() == "ATTITUDE_TARGET"]
    # (the first one in the window echoes the set-point before the z-only target)
    assert len(ignored) >= 10 and set(ignored[1:]) == {0.0}, ignored
    fall = [-m.z for m in window("thrust_ignore_after_z_position_target", "loiter_after_thrust_ignore")
            if m.get_type() == "LOCAL_POSITION_NED"]
    lost_m = fall[0] - min(fall)
    assert 0.5 < lost_m < 2.5, lost_m
    assert altitude_at["thrust_ignore_after_z_position_target"] > 5.0
