"""Ground-station client: the library behind ``quad-gcs`` (docs/protocol.md).

:class:`GcsClient` talks to a vehicle the way QGroundControl and MAVSDK do, over pymavlink's
``mavutil.mavlink_connection`` (MAVLink 2; default ``udpout:127.0.0.1:18570`` + instance):

* it is system 255 / component 190 and sends a GCS HEARTBEAT at 1 Hz while connected;
* it learns the vehicle's system and component id from the vehicle's HEARTBEAT;
* parameters: PARAM_REQUEST_LIST collected by index, missing indices re-requested with
  PARAM_REQUEST_READ by index; PARAM_SET after reading the param's type from the vehicle,
  INT32 (and the other integer types) encoded bytewise as PX4 does, re-sent on no answer,
  and successful only on a PARAM_VALUE echo of the requested value; PARAM_ERROR raises
  :class:`ParamRejected` with the MAV_PARAM_ERROR code and the value the vehicle reports
  back; QGroundControl ``.params`` save/load (:mod:`autopilot.gcs.param_protocol`);
* commands: COMMAND_LONG re-sent with ``confirmation`` incremented (as MAVSDK does) until a
  COMMAND_ACK arrives; takeoff altitude converted to AMSL with HOME_POSITION;
* offboard attitude: SET_ATTITUDE_TARGET streamed at 20 Hz, each with a thrust from a
  ground-side altitude hold (PX4 flies an ignored thrust as zero thrust), OFFBOARD selected
  after a few set-points, as PX4 requires (:mod:`autopilot.gcs.offboard`);
* :meth:`GcsClient.watch`: live telemetry snapshots (attitude, position, mode, gains);
* a public subscription API for tools built on the client (the ground tuner):
  :meth:`GcsClient.subscribe` hands every message from the vehicle to a callback, also those
  that arrive while the client waits for an answer; :meth:`GcsClient.add_poll_hook` runs a
  callback at a period during every wait; :meth:`GcsClient.poll`, :meth:`GcsClient.send`.

Every wait is bounded: each request is tried ``1 + retries`` times, ``timeout_s`` each, and
then :class:`GcsTimeout` is raised. Everything a caller gets wrong (a value that cannot be
encoded, an unknown mode name) is a :class:`ValueError`.
"""

from __future__ import annotations

import math
import os
import select
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from autopilot.gcs.param_protocol import PARAM_STALL_S, ParamProtocol  # noqa: F401
from autopilot.gcs.types import (  # noqa: F401  (the client's public names, re-exported)
    _GAIN_RE,
    CommandRejected,
    GcsError,
    GcsTimeout,
    LoadReport,
    Param,
    ParamRejected,
    Telemetry,
    VehicleState,
    command_name,
    param_error_name,
    result_name,
    values_equal,
)
from params.mavlink_codec import (
    raw_param_value,
    unpack_param_value,
)
from simlink.contract.frames import euler_to_quaternion  # noqa: F401 (the GCS API's, re-exported)
from simlink.contract.px4 import MODES, mode_from_px4

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 18570                 # the vehicle's GCS link (simlink.contract.ports.GCS_BIND_PORT)
DEFAULT_TIMEOUT_S = 1.0              # per attempt
DEFAULT_RETRIES = 3                  # re-sends after the first attempt
# where a ground station listens (QGroundControl's udpin; PX4 SITL's GCS link sends there)
LISTEN_URL = "udpin:0.0.0.0:14550"
GCS_SYSTEM_ID, GCS_COMPONENT_ID = 255, mavlink.MAV_COMP_ID_MISSIONPLANNER   # 255 / 190
SETPOINT_RATE_HZ = 20.0
POLL_PERIOD_S = 0.02                 # a wait looks at its socket (and its poll hooks) this often

PX4_MAIN_MODE_OFFBOARD = MODES["offboard"][0]

MODE_ALIASES = {
    "loiter": "hold", "auto.loiter": "hold", "auto.takeoff": "takeoff", "auto.land": "land",
    "auto.mission": "mission", "posctl": "position",
}


@dataclass(frozen=True)
class Subscription:
    """A callback :meth:`GcsClient.subscribe` calls with every message from the vehicle whose
    type is one of ``kinds`` (every type when None)."""

    callback: Callable
    kinds: frozenset[str] | None = None


@dataclass
class PollHook:
    """A callback :meth:`GcsClient.add_poll_hook` calls at least every ``period_s`` during
    every wait of the client."""

    callback: Callable[[], None]
    period_s: float
    due: float = 0.0


def default_url(instance: int = 0) -> str:
    return f"udpout:{DEFAULT_HOST}:{DEFAULT_PORT + instance}"


def resolve_mode(name: str) -> str:
    """A mode name (ours, or PX4's: AUTO.LOITER, POSCTL, ...) -> the commander's name."""
    key = name.strip().lower()
    key = MODE_ALIASES.get(key, key)
    if key not in MODES:
        raise ValueError(f"unknown mode {name!r} (choose from {', '.join(MODES)})")
    return key


# ---------------------------------------------------------------------------
# the client
# ---------------------------------------------------------------------------

def _use_mavlink2() -> None:
    """Make mavutil's connections speak MAVLink 2.

    mavutil picks its wire protocol from ``MAVLINK20`` in the environment when a dialect is
    set (and sets it itself on the first MAVLink 2 frame it receives); this sets it when a
    connection is opened, not as a side effect of importing this module."""
    if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":
        os.environ["MAVLINK20"] = "1"
        mavutil.set_dialect("common")


class GcsClient(ParamProtocol):
    """One ground-station connection to one vehicle. Use as a context manager."""

    def __init__(self, url: str | None = None, *, instance: int = 0,
                 signing_key: bytes | None = None, timeout_s: float = DEFAULT_TIMEOUT_S,
                 retries: int = DEFAULT_RETRIES, target_system: int | None = None,
                 source_system: int = GCS_SYSTEM_ID, source_component: int = GCS_COMPONENT_ID,
                 heartbeat_period_s: float = 1.0,
                 receive_buffer_bytes: int | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep):
        """``clock`` (seconds, monotonic) and ``sleep`` time every deadline, retry and
        set-point stream; tests may pass a simulated pair. ``receive_buffer_bytes`` enlarges
        a UDP socket's receive buffer (fast telemetry read by a busy process)."""
        if timeout_s <= 0 or not math.isfinite(timeout_s):
            raise ValueError(f"timeout must be a positive number of seconds, got {timeout_s!r}")
        if retries < 0:
            raise ValueError(f"retries must be >= 0, got {retries}")
        if signing_key is not None and len(signing_key) != 32:
            raise ValueError(f"a signing key is 32 bytes, got {len(signing_key)}")
        self.url = url or default_url(instance)
        self.signing_key = signing_key
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        self.source_system = source_system
        self.source_component = source_component
        self.heartbeat_period_s = heartbeat_period_s
        self.receive_buffer_bytes = receive_buffer_bytes
        self.target_system = target_system
        self.target_component: int | None = None
        self.conn = None
        self.state = VehicleState()
        self.params: dict[str, Param] = {}          # every PARAM_VALUE seen, by name
        self.statustexts: deque[tuple[float, int, str]] = deque(maxlen=100)
        self.last_ack = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._heartbeat_thread: threading.Thread | None = None
        self._clock = clock
        self._sleep = sleep
        self._t0 = clock()
        self._subscriptions: list[Subscription] = []
        self._poll_hooks: list[PollHook] = []

    # -- connection ---------------------------------------------------------------------
    def __enter__(self) -> GcsClient:
        if self.conn is None:
            self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def attempts(self) -> int:
        return 1 + self.retries

    def connect(self) -> GcsClient:
        """Open the link, start the GCS heartbeat and wait for the vehicle's HEARTBEAT."""
        try:
            _use_mavlink2()
            self.conn = mavutil.mavlink_connection(self.url, source_system=self.source_system,
                                                   source_component=self.source_component,
                                                   dialect="common", autoreconnect=False)
        except Exception as exc:     # mavutil raises anything from ValueError to OSError
            raise ValueError(f"cannot open {self.url}: {exc}") from None
        sock = getattr(self.conn, "port", None)
        if self.receive_buffer_bytes and isinstance(sock, socket.socket):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, self.receive_buffer_bytes)
        if self.signing_key is not None:
            from autopilot.mavlink import signing
            signing.configure(self.conn.mav, self.signing_key, link_id=0)
        self._stop.clear()
        self._send_heartbeat()
        self._heartbeat_thread = threading.Thread(target=self._heartbeat_loop, daemon=True,
                                                  name="gcs-heartbeat")
        self._heartbeat_thread.start()
        try:
            self._discover()
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        self._stop.set()
        if self._heartbeat_thread is not None:
            self._heartbeat_thread.join(2.0)
            self._heartbeat_thread = None
        if self.conn is not None:
            with self._lock:
                try:
                    self.conn.close()
                except OSError:
                    pass
            self.conn = None

    def _heartbeat_loop(self) -> None:
        while not self._stop.wait(self.heartbeat_period_s):
            self._send_heartbeat()

    def _send_heartbeat(self) -> None:
        self._send(self.conn.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS,
                                                  mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                                  mavlink.MAV_STATE_ACTIVE))

    def _send(self, msg) -> None:
        with self._lock:
            if self.conn is None:
                return
            try:
                self.conn.mav.send(msg)
            except OSError:
                pass          # UDP: nobody listening yet is not an error

    def _discover(self) -> None:
        """Wait for a vehicle HEARTBEAT; meanwhile ask for one (REQUEST_MESSAGE) so a
        vehicle that only just learnt of us answers at once instead of at its next beat."""
        def is_vehicle(m) -> bool:
            return (m.get_type() == "HEARTBEAT" and m.type != mavlink.MAV_TYPE_GCS
                    and m.autopilot != mavlink.MAV_AUTOPILOT_INVALID
                    and (self.target_system is None or m.get_srcSystem() == self.target_system))

        target = 0 if self.target_system is None else self.target_system
        for _ in range(self.attempts):
            self._send(self.conn.mav.command_long_encode(
                target, 0, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                mavlink.MAVLINK_MSG_ID_HEARTBEAT, 0, 0, 0, 0, 0, 0))
            hb = self._wait(is_vehicle, self.timeout_s)
            if hb is not None:
                self.target_system = hb.get_srcSystem()
                self.target_component = hb.get_srcComponent()
                self._dispatch(hb)
                return
        message = f"no vehicle HEARTBEAT on {self.url} after {self.attempts * self.timeout_s:g} s"
        if self.url.startswith("udpout:"):
            message += (". PX4 answers only the first ground station that talked to its GCS "
                        "link (QGroundControl, a MAVSDK app, another tool): listen where it "
                        f"sends instead, --connect {LISTEN_URL} (PX4 SITL instance N sends "
                        "to 14550 unless its mavlink start line says -o PORT), or close the "
                        "other ground station and restart PX4")
        raise self._timeout(message)

    def _timeout(self, message: str) -> GcsTimeout:
        """GcsTimeout, with the likely cause when signing is why nothing got through."""
        mav = self.conn.mav if self.conn is not None else None
        counters = getattr(mav, "signing_counters", None)
        if counters is not None and counters.rejected:
            message += (f" ({counters.rejected} message(s) from the vehicle failed the signature "
                        "check: wrong --signing-key?)")
        elif mav is not None and mav.signing.secret_key is None and mav.signing.sig_count:
            message += " (the vehicle signs its messages: it probably needs --signing-key)"
        return GcsTimeout(message)

    # -- the public receive/send API ------------------------------------------------------
    def subscribe(self, callback: Callable, kinds: Iterable[str] | None = None) -> Subscription:
        """Call ``callback(msg)`` with every message from the vehicle (of the types ``kinds``,
        or all), as it is dispatched: during :meth:`poll` and during every wait of the
        client's own requests (a PARAM_SET's echo, a COMMAND_ACK), so no telemetry is missed
        while a request waits. An exception the callback raises ends that wait."""
        subscription = Subscription(callback, None if kinds is None else frozenset(kinds))
        self._subscriptions.append(subscription)
        return subscription

    def unsubscribe(self, subscription: Subscription) -> None:
        if subscription in self._subscriptions:
            self._subscriptions.remove(subscription)

    def add_poll_hook(self, callback: Callable[[], None], period_s: float = 0.05) -> PollHook:
        """Call ``callback()`` at least every ``period_s`` (wall clock) during every wait and
        :meth:`poll`, whether messages arrive or not (a set-point stream, a link watchdog).
        An exception it raises ends the wait and propagates to the caller."""
        if not period_s > 0:
            raise ValueError(f"period must be > 0 s, got {period_s!r}")
        hook = PollHook(callback, float(period_s))
        self._poll_hooks.append(hook)
        return hook

    def remove_poll_hook(self, hook: PollHook) -> None:
        if hook in self._poll_hooks:
            self._poll_hooks.remove(hook)

    def poll(self, timeout_s: float) -> None:
        """Receive and dispatch what arrives within ``timeout_s``."""
        deadline = self._clock() + timeout_s
        while self._next_message(deadline) is not None:
            if self._clock() >= deadline:
                break

    def send(self, msg) -> None:
        """Send one encoded message (``client.conn.mav.*_encode(...)``) on the link."""
        self._send(msg)

    def time_boot_ms(self) -> int:
        """This client's own boot clock, for the ``time_boot_ms`` of what it sends."""
        return int((self._clock() - self._t0) * 1000) & 0xFFFFFFFF

    def _run_poll_hooks(self) -> None:
        if not self._poll_hooks:
            return
        now = self._clock()
        for hook in list(self._poll_hooks):
            if now >= hook.due:
                hook.due = now + hook.period_s
                hook.callback()

    # -- receiving ------------------------------------------------------------------------
    def _next_message(self, deadline: float):
        """The next message (dispatched) before ``deadline``, or None."""
        conn = self.conn
        while True:
            self._run_poll_hooks()
            with self._lock:
                try:
                    msg = conn.recv_msg()
                except OSError:
                    msg = None
            if msg is not None:
                if msg.get_type() == "BAD_DATA":
                    continue
                if self.target_system is not None and self._from_vehicle(msg):
                    self._dispatch(msg)
                return msg
            remaining = deadline - self._clock()
            if remaining <= 0:
                return None
            fd = getattr(conn, "fd", None)
            if fd is None:
                self._sleep(min(remaining, 0.01))
            else:
                try:
                    select.select([fd], [], [], min(remaining, POLL_PERIOD_S))
                except (OSError, ValueError):
                    self._sleep(min(remaining, 0.01))

    def _wait(self, match: Callable, timeout_s: float, tick: Callable[[], None] | None = None):
        """The first message ``match`` accepts within ``timeout_s``, or None; ``tick`` is
        called on every pass (a set-point stream keeps running while we wait)."""
        deadline = self._clock() + timeout_s
        while True:
            if tick is not None:
                tick()
                msg = self._next_message(min(deadline, self._clock() + 0.01))
            else:
                msg = self._next_message(deadline)
            if msg is not None and match(msg):
                return msg
            if self._clock() >= deadline:
                return None

    def _from_vehicle(self, msg) -> bool:
        return (msg.get_srcSystem() == self.target_system
                and (self.target_component is None or msg.get_srcComponent() == self.target_component))

    def _to_us(self, msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.source_system) and tc in (0, self.source_component)

    def _dispatch(self, msg) -> None:
        kind = msg.get_type()
        now = self._clock()
        state = self.state
        state.heard_at = now
        if kind == "HEARTBEAT":
            state.custom_mode = msg.custom_mode
            state.base_mode = msg.base_mode
            state.system_status = msg.system_status
            state.autopilot = msg.autopilot
        elif kind == "ATTITUDE":
            state.attitude = msg
        elif kind == "LOCAL_POSITION_NED":
            state.local_position = msg
        elif kind == "HOME_POSITION":
            state.home = msg
        elif kind == "STATUSTEXT":
            self.statustexts.append((now, msg.severity, msg.text))
        elif kind == "PARAM_VALUE":
            self.params[msg.param_id] = self._param_from(msg)
        elif kind == "NAMED_VALUE_FLOAT" and msg.name.startswith("SM_"):
            state.smesc[msg.name] = msg.value
        for subscription in list(self._subscriptions):
            if subscription.kinds is None or kind in subscription.kinds:
                subscription.callback(msg)

    @staticmethod
    def _param_from(msg) -> Param:
        return Param(msg.param_id, unpack_param_value(raw_param_value(msg), msg.param_type),
                     msg.param_type, msg.param_index, msg.param_count)

    def _is(self, msg, kind: str) -> bool:
        return msg.get_type() == kind and self._from_vehicle(msg)

    # -- state ----------------------------------------------------------------------------
    @property
    def mode(self) -> str:
        cm = self.state.custom_mode
        if cm is None:
            return "unknown"
        return mode_from_px4(cm) or f"{cm:#010x}"

    @property
    def armed(self) -> bool:
        return bool(self.state.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    # -- commands -------------------------------------------------------------------------
    def command(self, command: int, *params: float, tick: Callable[[], None] | None = None) -> int:
        """COMMAND_LONG, re-sent with ``confirmation`` + 1 until a COMMAND_ACK; its MAV_RESULT."""
        if len(params) > 7:
            raise ValueError("COMMAND_LONG has 7 params")
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        ts, tc = self.target_system, self.target_component

        def is_ack(m) -> bool:
            return self._is(m, "COMMAND_ACK") and m.command == command and self._to_us(m)

        for confirmation in range(self.attempts):
            self._send(self.conn.mav.command_long_encode(ts, tc, command, min(confirmation, 255), *p))
            ack = self._wait(is_ack, self.timeout_s, tick)
            while ack is not None and ack.result == mavlink.MAV_RESULT_IN_PROGRESS:
                ack = self._wait(is_ack, self.timeout_s, tick)
            if ack is not None:
                self.last_ack = ack
                return ack.result
        raise self._timeout(f"no COMMAND_ACK for {command_name(command)} after {self.attempts} attempts")

    def _accepted(self, command: int, *params: float, tick=None) -> None:
        sent_at = self._clock()
        result = self.command(command, *params, tick=tick)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise CommandRejected(result, command, self._reason_since(sent_at))

    def _reason_since(self, since: float) -> str | None:
        """The vehicle's STATUSTEXT explaining a refusal (it may follow the ACK)."""
        def reasons():
            return [text for t, sev, text in self.statustexts
                    if t >= since and sev <= mavlink.MAV_SEVERITY_WARNING]
        if not reasons():
            self._wait(lambda m: (self._is(m, "STATUSTEXT")
                                  and m.severity <= mavlink.MAV_SEVERITY_WARNING),
                       min(self.timeout_s, 0.3))
        found = reasons()
        return "; ".join(found) if found else None

    def arm(self) -> None:
        self._accepted(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def disarm(self, force: bool = False) -> None:
        self._accepted(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196 if force else 0)

    def home_position(self):
        """HOME_POSITION (requested with MAV_CMD_REQUEST_MESSAGE if not seen yet)."""
        if self.state.home is None:
            self._accepted(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
            if self.state.home is None:    # the message comes before the ACK; allow for reordering
                self._wait(lambda m: self._is(m, "HOME_POSITION"), self.timeout_s)
            if self.state.home is None:
                raise self._timeout("the vehicle accepted the HOME_POSITION request but sent none")
        return self.state.home

    def takeoff(self, alt_m_above_home: float) -> float:
        """MAV_CMD_NAV_TAKEOFF to ``alt_m_above_home``; returns the AMSL altitude sent."""
        alt = float(alt_m_above_home)
        if not math.isfinite(alt):
            raise ValueError(f"takeoff altitude must be a finite number of metres, got {alt_m_above_home!r}")
        amsl = self.home_position().altitude * 1e-3 + alt
        nan = math.nan
        self._accepted(mavlink.MAV_CMD_NAV_TAKEOFF, nan, 0, 0, nan, nan, nan, amsl)
        return amsl

    def land(self) -> None:
        nan = math.nan
        self._accepted(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, nan, nan, nan, nan)

    def set_mode(self, name: str, tick=None) -> str:
        mode = resolve_mode(name)
        main, sub = MODES[mode]
        self._accepted(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                       main, sub, tick=tick)
        return mode

    # -- offboard -------------------------------------------------------------------------
    def attitude(self, roll_deg: float, pitch_deg: float, yaw_deg: float,
                 alt_m: float | None = None, duration_s: float = 5.0,
                 rate_hz: float = SETPOINT_RATE_HZ, then_mode: str | None = "hold",
                 on_tick: Callable[[], None] | None = None) -> None:
        """Fly an attitude in OFFBOARD for ``duration_s`` (wall clock), then ``then_mode``,
        with a thrust from a ground-side altitude hold (:func:`autopilot.gcs.offboard.fly_attitude`)."""
        from autopilot.gcs.offboard import fly_attitude
        fly_attitude(self, roll_deg, pitch_deg, yaw_deg, alt_m, duration_s, rate_hz, then_mode,
                     on_tick)

    # -- telemetry ------------------------------------------------------------------------
    def snapshot(self) -> Telemetry:
        s = self.state
        att, pos = s.attitude, s.local_position
        t_ms = None
        for m in (att, pos):
            if m is not None:
                t_ms = max(t_ms or 0, m.time_boot_ms)
        gains = {name: p.value for name, p in sorted(self.params.items()) if _GAIN_RE.match(name)}
        return Telemetry(
            None if t_ms is None else t_ms * 1e-3, self.mode, self.armed,
            None if att is None else math.degrees(att.roll),
            None if att is None else math.degrees(att.pitch),
            None if att is None else math.degrees(att.yaw),
            None if pos is None else pos.x, None if pos is None else pos.y,
            None if pos is None else pos.z, gains, s.system_status, dict(s.smesc))

    def watch(self, interval_s: float = 0.5, gains: bool = True) -> Iterator[Telemetry]:
        """Snapshots every ``interval_s``; gains are read once, then follow PARAM_VALUE
        announcements (an online tuner's changes show up live). GcsTimeout if the vehicle
        falls silent for ``(1 + retries) * timeout_s``."""
        if not interval_s > 0:
            raise ValueError(f"interval must be > 0 s, got {interval_s!r}")
        if gains:
            self.param_list()     # fills self.params
        silent_limit = self.attempts * self.timeout_s
        next_emit = self._clock() + interval_s
        while True:
            self._next_message(next_emit)
            now = self._clock()
            if now >= next_emit:
                heard = self.state.heard_at
                if heard is None or now - heard > silent_limit:
                    raise self._timeout(f"no telemetry from the vehicle for {silent_limit:g} s")
                yield self.snapshot()
                next_emit = max(next_emit + interval_s, now)
