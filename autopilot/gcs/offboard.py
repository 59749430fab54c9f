"""Offboard attitude from the ground (``quad-gcs attitude``), as PX4 flies it.

PX4's OFFBOARD flies what the last set-point message says and nothing else; an attitude target
whose thrust is ignored commands zero thrust (mavlink_receiver.cpp). So every
SET_ATTITUDE_TARGET sent here carries a thrust, from a ground-side altitude hold
(:class:`autopilot.gcs.thrust_hold.ThrustHold`) around the vehicle's own hover thrust, and no
position target is ever mixed in.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable

from autopilot.gcs.client import PX4_MAIN_MODE_OFFBOARD, euler_to_quaternion, resolve_mode
from autopilot.gcs.thrust_hold import ThrustHold
from autopilot.gcs.types import GcsError, GcsTimeout, ParamRejected

# SET_ATTITUDE_TARGET type_mask: body rates ignored (1 | 2 | 4), attitude and thrust used
ATTITUDE_AND_THRUST_MASK = 0b0000_0111
OFFBOARD_WARMUP_SETPOINTS = 5        # PX4 wants a set-point stream before OFFBOARD is selected
HOVER_SAMPLE_S = 1.0                 # how long the vehicle's hover thrust is listened for
HOVER_SAMPLES_MIN = 3
HOVER_THRUST_PARAM = "MPC_THR_HOVER"  # PX4's hover thrust


def hover_thrust(client, listen_s: float = HOVER_SAMPLE_S) -> tuple[float, str]:
    """The vehicle's hover thrust and where it came from: the median ATTITUDE_TARGET thrust it
    reports while it hovers (what its own controllers command), else PX4's MPC_THR_HOVER."""
    samples: list[float] = []

    def on_target(msg) -> None:
        if 0.05 <= msg.thrust <= 0.95:
            samples.append(msg.thrust)

    subscription = client.subscribe(on_target, ("ATTITUDE_TARGET",))
    try:
        client.poll(listen_s)
    finally:
        client.unsubscribe(subscription)
    if len(samples) >= HOVER_SAMPLES_MIN:
        return statistics.median(samples), "ATTITUDE_TARGET"
    try:
        value = float(client.param_get(HOVER_THRUST_PARAM).value)
    except (ParamRejected, GcsTimeout):
        value = math.nan
    if 0.05 <= value <= 0.95:
        return value, HOVER_THRUST_PARAM
    raise GcsError("cannot tell the vehicle's hover thrust: it streams no ATTITUDE_TARGET with "
                   f"a thrust and has no {HOVER_THRUST_PARAM}; an offboard attitude needs one "
                   "(an ignored thrust is zero thrust)")


def fly_attitude(client, roll_deg: float, pitch_deg: float, yaw_deg: float,
                 alt_m: float | None = None, duration_s: float = 5.0, rate_hz: float = 20.0,
                 then_mode: str | None = "hold", on_tick: Callable[[], None] | None = None) -> None:
    """Fly an attitude in OFFBOARD for ``duration_s`` (wall clock), then ``then_mode``.

    SET_ATTITUDE_TARGET at ``rate_hz``, each with the thrust that holds ``alt_m`` (local
    altitude, up) or, without it, the altitude the vehicle had: the vertical loop runs here,
    on LOCAL_POSITION_NED, tilt-compensated with ATTITUDE. OFFBOARD is selected after a few
    set-points, as PX4 requires.
    """
    values = (roll_deg, pitch_deg, yaw_deg) + (() if alt_m is None else (alt_m,))
    if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
        raise ValueError("attitude angles and altitude must be finite numbers")
    if not (abs(roll_deg) < 90 and abs(pitch_deg) < 90):
        raise ValueError("roll and pitch must be within (-90, 90) degrees")
    if not duration_s >= 0 or not math.isfinite(duration_s):
        raise ValueError(f"duration must be >= 0 s, got {duration_s!r}")
    if not (math.isfinite(rate_hz) and rate_hz >= 2.0):
        raise ValueError(f"set-point rate must be >= 2 Hz (PX4's proof of life), got {rate_hz!r}")
    if then_mode is not None:
        resolve_mode(then_mode)
    position = client.state.local_position
    if position is None:
        client.poll(1.0)
        position = client.state.local_position
    if position is None:
        raise GcsTimeout("no LOCAL_POSITION_NED from the vehicle: the altitude hold needs it")
    hold = ThrustHold(hover_thrust(client)[0])
    altitude_sp = -position.z if alt_m is None else float(alt_m)
    q = euler_to_quaternion(math.radians(roll_deg), math.radians(pitch_deg), math.radians(yaw_deg))
    attitude = [0.0, 0.0]

    def on_telemetry(msg) -> None:
        if msg.get_type() == "LOCAL_POSITION_NED":
            hold.update(msg.time_boot_ms * 1e-3, -msg.z, -msg.vz, altitude_sp)
        else:
            attitude[:] = (msg.roll, msg.pitch)

    sent = 0

    def send_setpoint() -> None:
        nonlocal sent
        client.send(client.conn.mav.set_attitude_target_encode(
            client.time_boot_ms(), client.target_system, client.target_component,
            ATTITUDE_AND_THRUST_MASK, q, 0.0, 0.0, 0.0, hold.thrust(*attitude)))
        sent += 1
        if on_tick is not None:
            on_tick()

    subscription = client.subscribe(on_telemetry, ("LOCAL_POSITION_NED", "ATTITUDE"))
    hook = client.add_poll_hook(send_setpoint, 1.0 / rate_hz)
    try:
        while sent < OFFBOARD_WARMUP_SETPOINTS:
            client.poll(1.0 / rate_hz)
        mode = client.state.custom_mode
        if mode is None or (mode >> 16) & 0xFF != PX4_MAIN_MODE_OFFBOARD:
            client.set_mode("offboard")
        client.poll(duration_s)
        if then_mode is not None:
            client.set_mode(then_mode)
    finally:
        client.remove_poll_hook(hook)
        client.unsubscribe(subscription)
