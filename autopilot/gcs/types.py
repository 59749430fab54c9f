"""What the ground-station client hands out: its errors, params, telemetry snapshots and the
vehicle state it keeps (:mod:`autopilot.gcs.client` re-exports every name)."""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from params.mavlink_codec import format_param_value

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
    autopilot: int | None = None                 # HEARTBEAT.autopilot (MAV_AUTOPILOT)
    system_status: int | None = None
    attitude: object = None
    local_position: object = None
    home: object = None
    heard_at: float | None = None
    smesc: dict = field(default_factory=dict)    # latest SMESC NAMED_VALUE_FLOATs (SM_R_J, ...)
