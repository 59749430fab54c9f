"""The ground tuner's link to its vehicle: which URL, which kind of vehicle, the set-points.

Everything here talks MAVLink through :class:`autopilot.gcs.client.GcsClient`'s public API
(:meth:`~autopilot.gcs.client.GcsClient.subscribe`, ``add_poll_hook``, ``send``):

* **where to listen.** By default the tuner listens as QGroundControl does,
  ``udpin:0.0.0.0:14550``: PX4 SITL's GCS link sends there, and PX4 binds that link to its
  first UDP partner (mavlink_receiver.cpp), so a ``udpout:`` client that is not the first gets
  nothing (the client's error says so and what to do); this autopilot's GCS link sends there
  too and answers every peer;
* **which vehicle.** PX4 (HEARTBEAT autopilot MAV_AUTOPILOT_PX4 and PX4's param names, or a
  map that says ``autopilot: px4``) or this autopilot (``native``): how ATTITUDE_TARGET is
  stamped (PX4: the time the set-point was taken; here: sampled into the stream), where the
  hover thrust is read (PX4: MPC_THR_HOVER, when the vehicle's own ATTITUDE_TARGET does not
  show one);
* **the set-points**, by PX4's rules (the last set-point message defines what is controlled,
  an ignored thrust is zero thrust): an attitude or body-rate SET_ATTITUDE_TARGET always with
  its thrust, a full SET_POSITION_TARGET_LOCAL_NED (x, y, z and yaw) in the altitude phase;
  the two are never mixed;
* **link loss**: no telemetry for the timeout (wall clock) raises :class:`LinkLost` from any
  wait of the client.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from autopilot.gcs.client import LISTEN_URL, GcsClient, GcsTimeout, ParamRejected, euler_to_quaternion
from autopilot.gcs.offboard import HOVER_THRUST_PARAM
from autopilot.tuning.tuning_map import TuningMap

URL_SCHEMES = ("udp:", "udpin:", "udpout:", "udpbcast:", "tcp:", "tcpin:")
RECEIVE_BUFFER_BYTES = 1 << 22      # 250 Hz x 2 streams: ride out a busy ground station
# SET_ATTITUDE_TARGET type_mask (ATTITUDE_TARGET_TYPEMASK): thrust always used
ATTITUDE_MASK = 0b0000_0111         # body rates ignored, attitude and thrust used
RATES_MASK = 0b1000_0000            # attitude ignored, body rates and thrust used
# SET_POSITION_TARGET_LOCAL_NED: x, y, z and yaw used (velocity, acceleration, yaw rate not)
POSITION_YAW_MASK = 0b1001_1111_1000
PX4_PROBE_PARAM = "MC_ROLLRATE_P"    # a PX4 multicopter has it; this autopilot does not


class TunerError(Exception):
    """The session could not start (nothing was written to the vehicle)."""


class LinkLost(GcsTimeout):
    """No telemetry for the link-loss timeout."""


@dataclass(frozen=True)
class VehicleProfile:
    """What differs between the vehicles the tuner knows (see the module docstring)."""

    name: str                       # "px4" | "native"
    echo_stamp: str                 # ATTITUDE_TARGET time: "receipt" (PX4) | "sample"
    hover_param: str | None = None  # where the hover thrust is, if the vehicle has one
    drift_hold: bool = False        # a ground-side horizontal hold under attitude set-points


PX4 = VehicleProfile("px4", "receipt", HOVER_THRUST_PARAM, drift_hold=True)
NATIVE = VehicleProfile("native", "sample")


def check_url(url: str) -> None:
    """TunerError for a URL pymavlink would misread (before any socket is opened)."""
    if url.startswith(URL_SCHEMES):
        scheme, _, rest = url.partition(":")
        host, sep, port = rest.rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise TunerError(f"bad URL {url!r}: expected {scheme}:HOST:PORT")
        return
    if url.startswith(("/dev/", "COM")):
        return                                        # a serial device (pymavlink's spelling)
    raise TunerError(f"bad URL {url!r}: expected udpin:HOST:PORT, udpout:HOST:PORT, "
                     "tcp:HOST:PORT or a serial device")


def open_link(url: str = LISTEN_URL, signing_key: bytes | None = None,
              timeout_s: float = 1.0) -> GcsClient:
    """A connected client (the vehicle's HEARTBEAT seen). A ``udpin:`` port that another
    program holds is a TunerError that names the fix."""
    client = GcsClient(url, signing_key=signing_key, timeout_s=timeout_s,
                       receive_buffer_bytes=RECEIVE_BUFFER_BYTES)
    try:
        return client.connect()
    except ValueError as exc:
        if url.startswith("udpin:") and "in use" in str(exc).lower():
            raise TunerError(f"cannot listen on {url}: another program (QGroundControl?) holds "
                             "the port; close it, or listen where the vehicle sends instead "
                             "(--connect udpin:0.0.0.0:PORT)") from None
        raise


def detect_profile(client: GcsClient, tuning_map: TuningMap) -> VehicleProfile:
    """PX4 or this autopilot: the map's ``autopilot`` key if it has one, else PX4 when the
    vehicle says MAV_AUTOPILOT_PX4 and has PX4's param names (this autopilot says PX4 too, as
    PX4 SITL does, but has none of them)."""
    if tuning_map.autopilot is not None:
        return PX4 if tuning_map.autopilot == "px4" else NATIVE
    if client.state.autopilot != mavlink.MAV_AUTOPILOT_PX4:
        return NATIVE
    try:
        client.param_get(PX4_PROBE_PARAM)
    except (ParamRejected, GcsTimeout):
        return NATIVE
    return PX4


class Setpoints:
    """The three set-point messages the tuner sends, encoded for ``client``'s vehicle."""

    def __init__(self, client: GcsClient):
        self.client = client

    def _target(self) -> tuple[int, int, int]:
        c = self.client
        return c.time_boot_ms(), c.target_system, c.target_component

    def attitude(self, roll_rad: float, pitch_rad: float, yaw_rad: float, thrust: float) -> None:
        c = self.client
        q = euler_to_quaternion(roll_rad, pitch_rad, yaw_rad)
        c.send(c.conn.mav.set_attitude_target_encode(*self._target(), ATTITUDE_MASK, q,
                                                     0.0, 0.0, 0.0, thrust))

    def rates(self, roll_rad_s: float, pitch_rad_s: float, yaw_rad_s: float, thrust: float) -> None:
        c = self.client
        c.send(c.conn.mav.set_attitude_target_encode(*self._target(), RATES_MASK,
                                                     (1.0, 0.0, 0.0, 0.0), roll_rad_s,
                                                     pitch_rad_s, yaw_rad_s, thrust))

    def position(self, north_m: float, east_m: float, altitude_m: float, yaw_rad: float) -> None:
        c = self.client
        c.send(c.conn.mav.set_position_target_local_ned_encode(
            *self._target(), mavlink.MAV_FRAME_LOCAL_NED, POSITION_YAW_MASK, north_m, east_m,
            -altitude_m, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, yaw_rad, 0.0))


class LinkWatchdog:
    """Runs in every wait of the client (a poll hook, at least every 50 ms): ``tick`` (the
    set-point stream's fallback), then, while armed, :class:`LinkLost` after ``timeout_s`` of
    wall time without telemetry. Disarms itself when it fires, so the restore that follows
    can wait on the same link."""

    def __init__(self, client: GcsClient, timeout_s: float, tick: Callable[[], None]):
        self.timeout_s = timeout_s
        self.tick = tick
        self.armed = False
        self.last_telemetry = time.monotonic()
        self._hook = client.add_poll_hook(self._check, 0.05)
        self._client = client

    def heard(self) -> None:
        self.last_telemetry = time.monotonic()

    def silent_s(self) -> float:
        return time.monotonic() - self.last_telemetry

    def _check(self) -> None:
        self.tick()
        if self.armed and self.silent_s() > self.timeout_s:
            self.armed = False
            raise LinkLost(f"link lost: no telemetry for {self.timeout_s:g} s")

    def close(self) -> None:
        self._client.remove_poll_hook(self._hook)
