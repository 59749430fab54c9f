"""GroundLinks against absurd input, on loopback sockets with no simulator process (docs/protocol.md).

Found by the fuzz test (tests/sitl/test_fuzz_links.py): each of these once crashed the
autopilot, went unanswered, lost a peer's message or acted on a non-finite parameter.
"""

from __future__ import annotations

import math
import select
import socket
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot.mavlink.endpoint import MavlinkEndpoint
from autopilot.mavlink.gcs_link import GroundLinks
from autopilot.vehicle.flight_stack import FlightStack
from params.schema import ParamSchema
from params.store import ParamStore
from simlink.contract.wire import HilStateQuaternion

NAN, INF = float("nan"), float("inf")


@pytest.fixture
def links():
    store = ParamStore(ParamSchema.load())
    store.set("SYS_EST_SRC", 0)      # the state source: these tests feed HIL_STATE_QUATERNION
    stack = FlightStack(store)
    endpoint = MavlinkEndpoint("gcs", ("127.0.0.1", 0), None, 1)
    ground = GroundLinks(stack, store, [endpoint], 1)
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(0.1)
    yield ground, endpoint, gcs
    gcs.close()
    endpoint.close()


def exchange(ground, endpoint, gcs, *datagrams, expect=None):
    """Send datagrams from ``gcs``, let the links poll, return what came back (parsed)."""
    for data in datagrams:
        gcs.sendto(data, endpoint.address)
    if datagrams:        # (loopback: they are queued at once; wait until the socket says so)
        select.select([endpoint.sock], [], [], 1.0)
    ground.poll(endpoint, time.monotonic())
    parser = mavlink.MAVLink(None)
    out = []
    try:
        while True:
            out += parser.parse_buffer(gcs.recv(65535)) or []
    except TimeoutError:
        pass
    return [m for m in out if expect is None or m.get_type() == expect]


def _stream_for(ground, gcs, state, start_us: int, seconds: float) -> list:
    """Feed ``state`` for ``seconds`` of sim time; the messages the GCS received meanwhile."""
    parser = mavlink.MAVLink(None)
    out = []
    for t_us in range(start_us, start_us + int(seconds * 1e6), 10_000):
        ground.stack.handle_sim_frame(state._replace(time_usec=t_us), None)
        ground.on_sim_step(t_us)      # GLOBAL_POSITION_INT's heading was int(NaN): ValueError
        try:
            while True:
                out += parser.parse_buffer(gcs.recv(65535)) or []
        except TimeoutError:
            pass
    return out


def test_nan_estimate_skips_telemetry_instead_of_crashing(links):
    ground, endpoint, gcs = links
    gcs.settimeout(0.001)
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    exchange(ground, endpoint, gcs, mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav))  # a peer now
    nan_state = HilStateQuaternion(1000, (NAN, NAN, NAN, NAN), NAN, NAN, NAN, 0, 0, 0,
                                   0, 0, 0, 0, 0, 0, 0, 0)
    during = _stream_for(ground, gcs, nan_state, 1000, 1.2)
    kinds = {m.get_type() for m in during}
    assert {"HEARTBEAT", "ATTITUDE"} <= kinds         # the links keep running (float fields carry NaN)
    assert "GLOBAL_POSITION_INT" not in kinds         # no integer encoding of NaN: skipped
    level = HilStateQuaternion(0, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0, 0, 0,
                               0, 0, 0, 0, 0, 0, 0, 0)
    after = _stream_for(ground, gcs, level, 1_300_000, 1.2)
    assert {"ATTITUDE", "GLOBAL_POSITION_INT"} <= {m.get_type() for m in after}


def test_partial_frame_does_not_swallow_the_next_datagram(links):
    ground, endpoint, gcs = links
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    request = mav.param_request_read_encode(1, 1, b"ALT_KP", -1).pack(mav)
    values = exchange(ground, endpoint, gcs, b"\xfd\xff\x00", request, expect="PARAM_VALUE")
    assert [m.param_id for m in values] == ["ALT_KP"]
    assert endpoint.counters.bad_datagrams == 1


@pytest.mark.parametrize("command, params", [
    (176, (NAN,) * 7), (176, (INF,) * 7), (176, (1, 1e9, 0, 0, 0, 0, 0)),
    (511, (INF, INF, 0, 0, 0, 0, 0)), (511, (0, INF, 0, 0, 0, 0, 0)),
    (512, (INF,) * 7), (400, (INF,) * 7), (400, (NAN, 21196, 0, 0, 0, 0, 0)),
    (212, (INF, NAN, 0, 0, 0, 0, 0)), (212, (1e9, 0, 0, 0, 0, 0, 0)),
])
def test_non_finite_command_params_are_denied_and_acknowledged(links, command, params):
    ground, endpoint, gcs = links
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    frame = mav.command_long_encode(1, 1, command, 0, *params).pack(mav)
    acks = exchange(ground, endpoint, gcs, frame, expect="COMMAND_ACK")
    assert [(a.command, a.result) for a in acks] == [(command, mavlink.MAV_RESULT_DENIED)]
    assert ground.store.get("SMESC_EN") == 0 and ground.stack.autotune is None
    assert not ground.stack.commander.armed
    assert ground.streams.intervals_us[mavlink.MAVLINK_MSG_ID_HEARTBEAT] == 1_000_000
    assert sum(e.counters.failed_messages for e in ground.endpoints) == 0


def test_drop_summary_is_rate_limited(links):
    ground, endpoint, gcs = links
    exchange(ground, endpoint, gcs, b"garbage", b"\xfe\x01")
    sent = []
    ground.statustext = lambda severity, text: sent.append(text)
    ground.on_idle(100.0)
    ground.on_idle(101.0)                      # nothing new, and within 5 s: silent
    exchange(ground, endpoint, gcs, b"more garbage")
    ground.on_idle(102.0)                      # new drops, but within 5 s: still silent
    ground.on_idle(105.5)
    assert sent == ["Drops: gcs 2 fail 0", "Drops: gcs 3 fail 0"]
    status = ground._stream_message(mavlink.MAVLINK_MSG_ID_SYS_STATUS)
    assert status.errors_comm == 3 and status.drop_rate_comm == 10000   # nothing good yet
    assert math.isfinite(status.drop_rate_comm)


def test_default_streams_never_share_a_step_and_keep_their_rates(links, monkeypatch):
    """Each stream starts in its own 1 ms slot, so the lockstep never waits for a burst of
    telemetry in one step; the rates are unchanged (10 s of 1 kHz steps)."""
    from pymavlink.dialects.v20 import development

    from autopilot.mavlink.streams import CONDITIONAL_STREAMS, DEFAULT_RATES_HZ

    ground, _, _ = links
    sent: list[tuple[int, str]] = []
    step = {"t": 0}
    monkeypatch.setattr(ground, "_broadcast", lambda msg: sent.append((step["t"], msg.get_type())))
    state = HilStateQuaternion(0, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 473977420, 85455940,
                               488000, 0, 0, 0, 0, 0, 0, 0, 0)
    for k in range(10_000):
        t_us = k * 1000
        step["t"] = t_us
        ground.stack.handle_sim_frame(state._replace(time_usec=t_us), None)
        ground.on_sim_step(t_us)
    per_step: dict[int, int] = {}
    for t_us, _ in sent:
        per_step[t_us] = per_step.get(t_us, 0) + 1
    assert max(per_step.values()) == 1
    counts: dict[str, int] = {}
    for _, name in sent:
        counts[name] = counts.get(name, 0) + 1
    for msg_id, hz in DEFAULT_RATES_HZ.items():
        if msg_id in CONDITIONAL_STREAMS:
            continue
        name = development.mavlink_map[msg_id].msgname     # (CURRENT_MODE is not in common)
        assert abs(counts.get(name, 0) - 10.0 * hz) <= 1, (name, counts.get(name))


def test_sequence_numbers_advance_per_message(links):
    """Each message the vehicle sends carries the next sequence number, so a ground station
    can count what the link lost (the seq was 0 on every message once)."""
    ground, endpoint, gcs = links
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    requests = [mav.param_request_read_encode(1, 1, name, -1).pack(mav)
                for name in (b"ALT_KP", b"ALT_KI", b"ALT_KD")]
    values = exchange(ground, endpoint, gcs, *requests, expect="PARAM_VALUE")
    assert len(values) == 3
    seqs = [m.get_seq() for m in values]
    assert seqs == [(seqs[0] + i) % 256 for i in range(3)], seqs


def test_stream_skip_interval_sends_exactly_what_the_full_loop_sends(monkeypatch):
    """on_sim_step skips the stream loop while no stream can be due; a twin that runs the
    loop at every step sends the same messages at the same steps, with rate changes
    (MAV_CMD_SET_MESSAGE_INTERVAL), a stopped stream and time going backwards."""
    from pymavlink.dialects.v20 import development

    from autopilot.mavlink.streams import CONDITIONAL_STREAMS, DEFAULT_RATES_HZ

    def make():
        store = ParamStore(ParamSchema.load())
        store.set("SYS_EST_SRC", 0)      # the state source: HIL_STATE_QUATERNION frames below
        stack = FlightStack(store)
        endpoint = MavlinkEndpoint("gcs", ("127.0.0.1", 0), None, 1)
        ground = GroundLinks(stack, store, [endpoint], 1)
        sent = []
        monkeypatch.setattr(ground, "_broadcast", lambda msg, s=sent, g=ground: s.append(
            (g.stack.last_time_us, msg.get_type(), tuple(sorted(msg.to_dict().items())))))
        return ground, endpoint, sent

    (fast, fast_ep, fast_sent), (full, full_ep, full_sent) = make(), make()
    state = HilStateQuaternion(0, (1.0, 0.0, 0.0, 0.0), 0.01, 0.0, 0.0, 473977420, 85455940,
                               490000, 10, -5, 0, 0, 0, 0, 0, 0)
    times = [k * 1000 for k in range(3000)] + [k * 1000 for k in range(1200, 2500)] \
        + [2_500_000 + k * 700 for k in range(2000)]
    try:
        for k, t_us in enumerate(times):
            if k == 800:
                for ground in (fast, full):
                    ground._set_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, 3000)
                    ground._set_interval(mavlink.MAVLINK_MSG_ID_SYS_STATUS, -1)
            if k == 3500:
                for ground in (fast, full):
                    ground._set_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, 0)
                    ground._set_interval(mavlink.MAVLINK_MSG_ID_VFR_HUD, 1700)
            if k == 5000:
                for ground in (fast, full):
                    ground.store.set("MPC_XY_CRUISE", 3.5)
            for ground in (fast, full):
                ground.stack.handle_sim_frame(state._replace(time_usec=t_us), None)
            full._streams_quiet = None           # the reference: the loop at every step
            fast.on_sim_step(t_us)
            full.on_sim_step(t_us)
    finally:
        fast_ep.close()
        full_ep.close()
    assert fast_sent == full_sent
    names = {name for _, name, _ in fast_sent}
    assert {development.mavlink_map[m].msgname for m in DEFAULT_RATES_HZ
            if m not in CONDITIONAL_STREAMS} <= names | {"SYS_STATUS"}
    assert "PARAM_VALUE" in names


# -- offboard set-points as PX4's mavlink receiver reads them (issue 19) ----------------------

Z_ONLY = 0b1111_1111_1011                 # SET_POSITION_TARGET_LOCAL_NED: z used, nothing else
ATTITUDE_THRUST_IGNORED = 0b0100_0111     # SET_ATTITUDE_TARGET: body rates and thrust ignored
ATTITUDE_AND_THRUST = 0b0000_0111         # body rates ignored, thrust used


def _setpoints(ground, endpoint, gcs, *messages):
    """Send offboard set-points (in this order, one datagram each); the STATUSTEXTs queued."""
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    frames = []
    for kind, *args in messages:
        if kind == "position":
            mask, z = args
            frames.append(mav.set_position_target_local_ned_encode(
                0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, mask, 0, 0, z, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav))
        else:
            mask, roll, thrust = args
            q = (math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0)
            frames.append(mav.set_attitude_target_encode(0, 1, 1, mask, q, 0, 0, 0, thrust).pack(mav))
    exchange(ground, endpoint, gcs, *frames)
    texts = [event.text for event in ground.stack.events]
    ground.stack.events.clear()
    return texts


def test_the_last_setpoint_message_defines_what_is_controlled(links):
    """An ignored thrust is zero thrust, and an attitude target never keeps an earlier
    altitude target (the GCS script that relied on it free-falls a PX4 vehicle); a position
    target after an attitude target keeps no attitude or thrust."""
    ground, endpoint, gcs = links
    commander = ground.stack.commander
    rotor_max_n = ground.stack.controller.mixer.rotor_thrust_max_n
    _setpoints(ground, endpoint, gcs, ("position", Z_ONLY, -5.0),
               ("attitude", ATTITUDE_THRUST_IGNORED, 0.1, 0.7))
    target = commander.offboard
    assert target.roll_rad == pytest.approx(0.1, abs=1e-6)
    assert target.thrust_n == 0.0 and target.altitude_m is None
    _setpoints(ground, endpoint, gcs, ("attitude", ATTITUDE_AND_THRUST, 0.0, 0.5))
    assert commander.offboard.thrust_n == pytest.approx(0.5 * 4.0 * rotor_max_n)
    _setpoints(ground, endpoint, gcs, ("position", Z_ONLY, -5.0))
    target = commander.offboard
    assert (target.roll_rad, target.pitch_rad, target.thrust_n) == (None, None, None)
    assert target.altitude_m == 5.0


def test_messages_that_set_nothing_px4_flies_are_not_setpoints(links):
    """PX4 publishes no offboard control mode for them, so they neither count as the stream
    OFFBOARD needs nor replace the target; body rates alone (PX4's rate mode) are refused,
    this autopilot having no rate loop."""
    ground, endpoint, gcs = links
    texts = _setpoints(ground, endpoint, gcs, ("attitude", 0b1000_0111, 0.0, 0.5),
                       ("attitude", 0b1100_0000, 0.0, 0.5), ("position", 0b1111_1111_1111, 0.0),
                       ("position", 0b1101_1111_1111, 0.0))
    assert ground.stack.commander.offboard is None
    assert texts == ["SET_ATTITUDE_TARGET: attitude and rates ignored",
                     "SET_ATTITUDE_TARGET: body rates not supported",
                     "SET_POSITION_TARGET_LOCAL_NED: nothing to fly"]
