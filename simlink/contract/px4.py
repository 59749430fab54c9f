"""PX4 conventions the vehicle and every ground station must agree on: the ``custom_mode``
numbers of the flight modes (main mode << 16 | sub mode << 24), and the MAV_RESULT and
MAV_SEVERITY values the commander answers with.
"""

from __future__ import annotations

PX4_MAIN_MODE_ALTCTL = 2
PX4_MAIN_MODE_POSCTL = 3
PX4_MAIN_MODE_STABILIZED = 7
PX4_MAIN_MODE_AUTO = 4
PX4_MAIN_MODE_OFFBOARD = 6
PX4_SUB_MODE_POSCTL_ORBIT = 1
PX4_SUB_MODE_AUTO_TAKEOFF = 2
PX4_SUB_MODE_AUTO_LOITER = 3
PX4_SUB_MODE_AUTO_MISSION = 4
PX4_SUB_MODE_AUTO_RTL = 5
PX4_SUB_MODE_AUTO_LAND = 6

MODES = {
    "hold": (PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_LOITER),
    "takeoff": (PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_TAKEOFF),
    "land": (PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_LAND),
    "mission": (PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_MISSION),
    "rtl": (PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_RTL),
    "offboard": (PX4_MAIN_MODE_OFFBOARD, 0),
    "position": (PX4_MAIN_MODE_POSCTL, 0),
    "altctl": (PX4_MAIN_MODE_ALTCTL, 0),
    "stabilized": (PX4_MAIN_MODE_STABILIZED, 0),
    "orbit": (PX4_MAIN_MODE_POSCTL, PX4_SUB_MODE_POSCTL_ORBIT),
}
MODE_BY_PX4 = {value: name for name, value in MODES.items()}

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
# MAV_SEVERITY
SEV_CRITICAL, SEV_ERROR, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 3, 4, 5, 6


def px4_custom_mode(mode: str) -> int:
    main, sub = MODES[mode]
    return (main << 16) | (sub << 24)


def mode_from_px4(custom_mode: int) -> str | None:
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    if main not in (PX4_MAIN_MODE_AUTO, PX4_MAIN_MODE_POSCTL):
        sub = 0
    return MODE_BY_PX4.get((main, sub))
