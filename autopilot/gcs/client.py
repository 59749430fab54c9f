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
  back; QGroundControl ``.params`` save/load;
* commands: COMMAND_LONG re-sent with ``confirmation`` incremented (as MAVSDK does) until a
  COMMAND_ACK arrives; takeoff altitude converted to AMSL with HOME_POSITION;
* offboard attitude: SET_ATTITUDE_TARGET streamed at 20 Hz (thrust ignored; the altitude,
  when given, from a z-only SET_POSITION_TARGET_LOCAL_NED), OFFBOARD selected after a few
  set-points, as PX4 requires;
* :meth:`GcsClient.watch`: live telemetry snapshots (attitude, position, mode, gains).

Every wait is bounded: each request is tried ``1 + retries`` times, ``timeout_s`` each, and
then :class:`GcsTimeout` is raised. Everything a caller gets wrong (a value that cannot be
encoded, an unknown mode name) is a :class:`ValueError`.
"""

from __future__ import annotations

import math
import os
import re
import select
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from params.mavlink_codec import (
    ParamSetExact,
    format_param_value,
    pack_param_value,
    raw_param_value,
    unpack_param_value,
)
from params.qgc_file import format_qgc_entries, parse_qgc_entries
from params.schema import ParamError
from simlink.atomic_io import write_atomic
from simlink.px4 import MODES, mode_from_px4

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 18570                 # the vehicle's GCS link (simlink.ports.GCS_BIND_PORT)
DEFAULT_TIMEOUT_S = 1.0              # per attempt
DEFAULT_RETRIES = 3                  # re-sends after the first attempt
GCS_SYSTEM_ID, GCS_COMPONENT_ID = 255, mavlink.MAV_COMP_ID_MISSIONPLANNER   # 255 / 190
SETPOINT_RATE_HZ = 20.0
OFFBOARD_WARMUP_SETPOINTS = 5        # PX4 wants a set-point stream before OFFBOARD is selected
PARAM_STALL_S = 0.3                  # a list download with no new index for this long: re-request

# SET_ATTITUDE_TARGET: body rates ignored (1 | 2 | 4), thrust ignored (64)
ATTITUDE_TYPE_MASK = 0b0100_0111
# SET_POSITION_TARGET_LOCAL_NED: everything ignored but z (bit 2 clear)
POSITION_Z_ONLY_MASK = 0b1111_1111_1011
PX4_MAIN_MODE_OFFBOARD = MODES["offboard"][0]

MODE_ALIASES = {
    "loiter": "hold", "auto.loiter": "hold", "auto.takeoff": "takeoff", "auto.land": "land",
    "auto.mission": "mission", "posctl": "position",
}

_PARAM_ERROR_NAMES = {1: "DOES_NOT_EXIST", 2: "VALUE_OUT_OF_RANGE", 3: "PERMISSION_DENIED",
                      4: "COMPONENT_NOT_FOUND", 5: "READ_ONLY", 6: "TYPE_UNSUPPORTED",
                      7: "TYPE_MISMATCH", 8: "READ_FAIL"}
_GAIN_RE = re.compile(r"^(?P<loop>[A-Z0-9_]+)_K(?P<term>[PID])$")


# ---------------------------------------------------------------------------
# errors
# ---------------------------------------------------------------------------

class GcsError(Exception):
    """Base of the client's errors."""


class GcsTimeout(GcsError):
    """No (complete) answer after every retry."""


def result_name(result: int) -> str:
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name.removeprefix("MAV_RESULT_") if entry is not None else str(result)


def command_name(command: int) -> str:
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else f"command {command}"


def param_error_name(code: int | None) -> str:
    if code is None:
        return "NOT_APPLIED"
    return _PARAM_ERROR_NAMES.get(code, f"error {code}")


class CommandRejected(GcsError):
    """COMMAND_ACK with a result other than ACCEPTED; ``text`` is the vehicle's STATUSTEXT."""

    def __init__(self, result: int, command: int | None = None, text: str | None = None):
        self.result = result
        self.command = command
        self.text = text
        what = command_name(command) if command is not None else "command"
        message = f"{what} rejected: {result_name(result)}"
        if text:
            message += f" ({text})"
        super().__init__(message)


class ParamRejected(GcsError):
    """The vehicle refused a param request: ``code`` is its MAV_PARAM_ERROR (None: it kept
    another value without saying why), ``value_in_effect`` the value it reports back."""

    def __init__(self, code: int | None, value_in_effect, name: str | None = None,
                 requested=None, param_type: int | None = None):
        self.code = code
        self.value_in_effect = value_in_effect
        self.name = name
        self.requested = requested
        self.param_type = param_type
        if code == mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST and requested is None:
            message = f"no parameter {name} on the vehicle (DOES_NOT_EXIST)"
        else:
            shown = "?" if requested is None else format_param_value(requested, param_type)
            message = f"{name} = {shown} rejected: {param_error_name(code)}"
            if value_in_effect is not None:
                message += f" (value in effect: {format_param_value(value_in_effect, param_type)})"
        super().__init__(message)


# ---------------------------------------------------------------------------
# param values on the wire: params.mavlink_codec (the vehicle's codec)
# ---------------------------------------------------------------------------

def values_equal(a, b) -> bool:
    return a == b     # NaN never equals: a NaN is never "accepted"


# ---------------------------------------------------------------------------
# data
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class Param:
    name: str
    value: int | float
    param_type: int
    index: int = -1
    count: int = 0

    @property
    def text(self) -> str:
        return format_param_value(self.value, self.param_type)


@dataclass
class LoadReport:
    """What :meth:`GcsClient.param_load` did: every param of the file is in one list."""

    changed: list[tuple[str, str, str]] = field(default_factory=list)    # name, old, new
    unchanged: list[str] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)          # name, reason

    @property
    def ok(self) -> bool:
        return not self.failed


@dataclass(frozen=True)
class Telemetry:
    """One snapshot of what the vehicle streams (None: not received yet)."""

    time_boot_s: float | None
    mode: str
    armed: bool
    roll_deg: float | None
    pitch_deg: float | None
    yaw_deg: float | None
    north_m: float | None
    east_m: float | None
    down_m: float | None
    gains: dict[str, int | float]
    system_status: int | None = None
    smesc: dict[str, float] = field(default_factory=dict)

    @property
    def altitude_m(self) -> float | None:
        return None if self.down_m is None else -self.down_m

    def line(self) -> str:
        def num(v, width=7, digits=2):
            return f"{'-':>{width}}" if v is None else f"{v:+{width}.{digits}f}"

        t = "-" if self.time_boot_s is None else f"{self.time_boot_s:.2f}s"
        parts = [f"t={t}", f"mode={self.mode}", "ARMED" if self.armed else "disarmed",
                 f"roll={num(self.roll_deg)}", f"pitch={num(self.pitch_deg)}",
                 f"yaw={num(self.yaw_deg)}", "deg",
                 f"N={num(self.north_m)}", f"E={num(self.east_m)}",
                 f"alt={num(self.altitude_m)}", "m"]
        groups: dict[str, dict[str, str]] = {}
        for name, value in self.gains.items():
            m = _GAIN_RE.match(name)
            if m:
                loop = m["loop"].rsplit("_", 1)[-1].lower()
                groups.setdefault(loop, {})[m["term"]] = format_param_value(value)
        if groups:
            parts.append("gains(P/I/D)")
            parts.extend(f"{loop}={g.get('P', '-')}/{g.get('I', '-')}/{g.get('D', '-')}"
                         for loop, g in groups.items())
        if self.smesc:
            # SMESC per-axis cost J, target g and sliding variable S (last update)
            parts.append("smesc")
            parts.extend(f"{name[3:]}={value:.4g}" for name, value in sorted(self.smesc.items()))
        return " ".join(parts)


@dataclass
class VehicleState:
    custom_mode: int | None = None
    base_mode: int = 0
    system_status: int | None = None
    attitude: object = None
    local_position: object = None
    home: object = None
    heard_at: float | None = None
    smesc: dict = field(default_factory=dict)    # latest SMESC NAMED_VALUE_FLOATs (SM_R_J, ...)


def default_url(instance: int = 0) -> str:
    return f"udpout:{DEFAULT_HOST}:{DEFAULT_PORT + instance}"


def resolve_mode(name: str) -> str:
    """A mode name (ours, or PX4's: AUTO.LOITER, POSCTL, ...) -> the commander's name."""
    key = name.strip().lower()
    key = MODE_ALIASES.get(key, key)
    if key not in MODES:
        raise ValueError(f"unknown mode {name!r} (choose from {', '.join(MODES)})")
    return key


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(w, x, y, z), ZYX Euler angles in radians, FRD body to NED (MAVLink's convention)."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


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


class GcsClient:
    """One ground-station connection to one vehicle. Use as a context manager."""

    def __init__(self, url: str | None = None, *, instance: int = 0,
                 signing_key: bytes | None = None, timeout_s: float = DEFAULT_TIMEOUT_S,
                 retries: int = DEFAULT_RETRIES, target_system: int | None = None,
                 source_system: int = GCS_SYSTEM_ID, source_component: int = GCS_COMPONENT_ID,
                 heartbeat_period_s: float = 1.0,
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep):
        """``clock`` (seconds, monotonic) and ``sleep`` time every deadline, retry and
        set-point stream; tests may pass a simulated pair."""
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
        raise self._timeout(f"no vehicle HEARTBEAT on {self.url} after "
                            f"{self.attempts * self.timeout_s:g} s")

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

    # -- receiving ------------------------------------------------------------------------
    def _next_message(self, deadline: float):
        """The next message (dispatched) before ``deadline``, or None."""
        conn = self.conn
        while True:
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
                    select.select([fd], [], [], min(remaining, 0.02))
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

    # -- params ---------------------------------------------------------------------------
    def param_list(self) -> list[Param]:
        """Every param, by index (PARAM_REQUEST_LIST, then missing indices by index)."""
        ts, tc = self.target_system, self.target_component
        got: dict[int, Param] = {}
        count: int | None = None
        self._send(self.conn.mav.param_request_list_encode(ts, tc))
        attempt = 0
        progressed = False
        while True:
            window = self.timeout_s if count is None else min(self.timeout_s, PARAM_STALL_S)
            msg = self._wait(lambda m: self._is(m, "PARAM_VALUE"), window)
            if msg is not None:
                if count is None or msg.param_count != count:
                    count = msg.param_count
                    got = {i: p for i, p in got.items() if i < count}
                if 0 <= msg.param_index < count and msg.param_index not in got:
                    got[msg.param_index] = self._param_from(msg)
                    progressed = True
                if len(got) >= count:
                    return [got[i] for i in range(count)]
                continue
            if progressed:
                attempt, progressed = 0, False
            if attempt >= self.retries:
                have = "nothing" if count is None else f"{len(got)} of {count}"
                raise self._timeout(f"param list incomplete after {self.attempts} attempts: "
                                 f"received {have}")
            attempt += 1
            if count is None:
                self._send(self.conn.mav.param_request_list_encode(ts, tc))
            else:
                for index in (i for i in range(count) if i not in got):
                    self._send(self.conn.mav.param_request_read_encode(ts, tc, b"", index))

    @staticmethod
    def _check_name(name: str) -> bytes:
        try:
            raw = name.encode("ascii")
        except UnicodeEncodeError:
            raise ValueError(f"param name {name!r} is not ASCII") from None
        if not 0 < len(raw) <= 16:
            raise ValueError(f"param name {name!r} must be 1 to 16 characters")
        return raw

    def _param_answer(self, name: str):
        return lambda m: (self._from_vehicle(m) and m.get_type() in ("PARAM_VALUE", "PARAM_ERROR")
                          and m.param_id == name)

    def param_get(self, name: str) -> Param:
        raw = self._check_name(name)
        ts, tc = self.target_system, self.target_component
        for _ in range(self.attempts):
            self._send(self.conn.mav.param_request_read_encode(ts, tc, raw, -1))
            msg = self._wait(self._param_answer(name), self.timeout_s)
            if msg is None:
                continue
            if msg.get_type() == "PARAM_ERROR":
                raise ParamRejected(msg.error, None, name)
            return self._param_from(msg)
        raise self._timeout(f"no answer for param {name} after {self.attempts} attempts")

    def param_set(self, name: str, value) -> Param:
        """Set ``name`` (its type read from the vehicle first); returns the echoed param."""
        return self._set(self.param_get(name), value)

    def _set(self, current: Param, value) -> Param:
        name = current.name
        try:
            raw_value = pack_param_value(value, current.param_type, name)
        except ParamError as exc:          # the codec's type/range errors: the caller's input
            raise ValueError(str(exc)) from None
        requested = unpack_param_value(raw_value, current.param_type)
        ts, tc = self.target_system, self.target_component
        other = None
        for _ in range(self.attempts):
            self._send(ParamSetExact(raw_value, ts, tc, name.encode("ascii"), current.param_type))
            deadline = self._clock() + self.timeout_s
            while True:
                msg = self._wait(self._param_answer(name), max(0.0, deadline - self._clock()))
                if msg is None:
                    break
                if msg.get_type() == "PARAM_ERROR":
                    # the vehicle follows its PARAM_ERROR with the value in effect
                    echo = self._wait(lambda m: self._is(m, "PARAM_VALUE") and m.param_id == name,
                                      min(self.timeout_s, 0.5))
                    in_effect = self._param_from(echo).value if echo is not None else None
                    raise ParamRejected(msg.error, in_effect, name, requested, current.param_type)
                echoed = self._param_from(msg)
                if values_equal(echoed.value, requested):
                    return echoed
                other = echoed.value       # an older value still in flight: keep waiting
        if other is not None:
            raise ParamRejected(None, other, name, requested, current.param_type)
        raise self._timeout(f"no PARAM_VALUE echo for {name} after {self.attempts} attempts")

    def param_save(self, path) -> list[Param]:
        """Every param, written atomically as a QGroundControl ``.params`` file."""
        params = self.param_list()
        text = format_qgc_entries(((p.name, p.value, p.param_type) for p in params),
                                  self.target_system, self.target_component)
        write_atomic(path, text)
        return params

    def param_load(self, path, on_change: Callable[[str, str, str], None] | None = None) -> LoadReport:
        """Set every param of a ``.params`` file that differs from the vehicle's value.

        A badly formed file raises :class:`~params.qgc_file.ParamFileError` (a
        ValueError) before anything is sent. Each param the vehicle refuses (or does not
        have, or that times out) is listed in ``LoadReport.failed``; the rest still load.
        """
        entries = parse_qgc_entries(path)
        on_vehicle = {p.name: p for p in self.param_list()}
        report = LoadReport()
        for entry in entries:
            current = on_vehicle.get(entry.name)
            if current is None:
                report.failed.append((entry.name, "no such parameter on the vehicle (DOES_NOT_EXIST)"))
                continue
            if current.param_type != entry.param_type:
                report.failed.append((entry.name, f"file has type {entry.param_type}, the vehicle "
                                                  f"{current.param_type} (TYPE_MISMATCH)"))
                continue
            try:
                wanted = unpack_param_value(pack_param_value(entry.value, current.param_type,
                                                             entry.name), current.param_type)
            except ParamError as exc:
                report.failed.append((entry.name, str(exc)))
                continue
            if values_equal(current.value, wanted):
                report.unchanged.append(entry.name)
                continue
            try:
                echoed = self._set(current, entry.value)
            except (ParamRejected, GcsTimeout) as exc:
                report.failed.append((entry.name, str(exc)))
                continue
            change = (entry.name, current.text, echoed.text)
            report.changed.append(change)
            if on_change is not None:
                on_change(*change)
        return report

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
    def _time_boot_ms(self) -> int:
        return int((self._clock() - self._t0) * 1000) & 0xFFFFFFFF

    def attitude(self, roll_deg: float, pitch_deg: float, yaw_deg: float,
                 alt_m: float | None = None, duration_s: float = 5.0,
                 rate_hz: float = SETPOINT_RATE_HZ, then_mode: str | None = "hold",
                 on_tick: Callable[[], None] | None = None) -> None:
        """Fly an attitude in OFFBOARD for ``duration_s`` (wall clock), then ``then_mode``.

        SET_ATTITUDE_TARGET at ``rate_hz`` with thrust ignored: the vehicle's altitude loop
        holds ``alt_m`` (sent as a z-only SET_POSITION_TARGET_LOCAL_NED) or, without it,
        the altitude it had. OFFBOARD is selected after a few set-points, as PX4 requires.
        """
        values = (roll_deg, pitch_deg, yaw_deg) + (() if alt_m is None else (alt_m,))
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
            raise ValueError("attitude angles and altitude must be finite numbers")
        if not (abs(roll_deg) < 90 and abs(pitch_deg) < 90):
            raise ValueError("roll and pitch must be within (-90, 90) degrees")
        if not duration_s >= 0 or not math.isfinite(duration_s):
            raise ValueError(f"duration must be >= 0 s, got {duration_s!r}")
        if then_mode is not None:
            resolve_mode(then_mode)
        q = euler_to_quaternion(math.radians(roll_deg), math.radians(pitch_deg),
                                math.radians(yaw_deg))
        ts, tc = self.target_system, self.target_component
        period = 1.0 / rate_hz
        sent = 0
        next_due = self._clock()

        def send_setpoint() -> None:
            nonlocal sent
            t_ms = self._time_boot_ms()
            # the altitude first: a z-only position target replaces the attitude target's
            # yaw on the vehicle, so the attitude target must come last
            if alt_m is not None:
                self._send(self.conn.mav.set_position_target_local_ned_encode(
                    t_ms, ts, tc, mavlink.MAV_FRAME_LOCAL_NED, POSITION_Z_ONLY_MASK,
                    0.0, 0.0, -float(alt_m), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
            self._send(self.conn.mav.set_attitude_target_encode(
                t_ms, ts, tc, ATTITUDE_TYPE_MASK, q, 0.0, 0.0, 0.0, 0.0))
            sent += 1

        def tick() -> None:
            nonlocal next_due
            now = self._clock()
            if now >= next_due:
                send_setpoint()
                next_due = max(next_due + period, now + 0.5 * period)
            if on_tick is not None:
                on_tick()

        while sent < OFFBOARD_WARMUP_SETPOINTS:
            self._wait(lambda m: False, max(0.0, next_due - self._clock()), tick)
        if (self.state.custom_mode is None
                or (self.state.custom_mode >> 16) & 0xFF != PX4_MAIN_MODE_OFFBOARD):
            self.set_mode("offboard", tick=tick)
        end = self._clock() + duration_s
        while self._clock() < end:
            self._wait(lambda m: False, end - self._clock(), tick)
        if then_mode is not None:
            self.set_mode(then_mode, tick=tick)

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
