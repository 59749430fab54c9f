"""The standard modes protocol (MAVLink's AVAILABLE_MODES, CURRENT_MODE, AVAILABLE_MODES_MONITOR,
MAV_CMD_DO_SET_STANDARD_MODE), as PX4's streams answer it (mavlink/streams/AVAILABLE_MODES.hpp,
CURRENT_MODE.hpp, lib/modes/standard_modes.hpp).

The three messages are in MAVLink's development dialect, which PX4 builds with; the link's
codec is common's, so they are built from the development dialect's classes and packed by the
link's own MAVLink instance (its sequence, ids and signing), byte for byte what a development
codec would send.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import development as dev

from simlink.contract.px4 import MODES, px4_custom_mode

MSG_ID_AVAILABLE_MODES = dev.MAVLINK_MSG_ID_AVAILABLE_MODES
MSG_ID_CURRENT_MODE = dev.MAVLINK_MSG_ID_CURRENT_MODE
MSG_ID_AVAILABLE_MODES_MONITOR = dev.MAVLINK_MSG_ID_AVAILABLE_MODES_MONITOR

#: each mode's MAV_STANDARD_MODE for a multicopter, as PX4's getStandardModeFromNavState
#: (Hold and Offboard have none: they are named instead)
STANDARD_MODES = {
    "position": dev.MAV_STANDARD_MODE_POSITION_HOLD,
    "altctl": dev.MAV_STANDARD_MODE_ALTITUDE_HOLD,
    "orbit": dev.MAV_STANDARD_MODE_ORBIT,
    "mission": dev.MAV_STANDARD_MODE_MISSION,
    "land": dev.MAV_STANDARD_MODE_LAND,
    "takeoff": dev.MAV_STANDARD_MODE_TAKEOFF,
    "rtl": dev.MAV_STANDARD_MODE_SAFE_RECOVERY,
}
# (orbit is entered by MAV_CMD_DO_ORBIT, which gives it its circle)
MODE_BY_STANDARD = {standard: mode for mode, standard in STANDARD_MODES.items() if mode != "orbit"}
#: PX4's nav_state_names (lib/modes/ui.hpp), sent as the name of a non-standard mode
MODE_NAMES = {"hold": "Hold", "takeoff": "Takeoff", "land": "Land", "mission": "Mission",
              "rtl": "Return", "offboard": "Offboard", "position": "Position",
              "altctl": "Altitude", "stabilized": "Stabilized", "orbit": "Orbit"}
#: in PX4's nav_state order (its mode_index order)
MODE_ORDER = ("altctl", "position", "mission", "hold", "rtl", "stabilized", "offboard",
              "takeoff", "land", "orbit")
assert set(MODE_ORDER) == set(MODES)
#: the mode set never changes while the vehicle runs: the monitor's sequence stays
MODES_SEQ = 0


def available_modes(index: int) -> list:
    """AVAILABLE_MODES for ``index`` (1-based, as requested by MAV_CMD_REQUEST_MESSAGE's
    param2), or every mode for 0; empty for an index past the last."""
    total = len(MODE_ORDER)
    if index == 0:
        chosen = range(1, total + 1)
    elif 1 <= index <= total:
        chosen = (index,)
    else:
        return []
    out = []
    for i in chosen:
        mode = MODE_ORDER[i - 1]
        standard = STANDARD_MODES.get(mode, dev.MAV_STANDARD_MODE_NON_STANDARD)
        name = b"" if standard != dev.MAV_STANDARD_MODE_NON_STANDARD else MODE_NAMES[mode].encode()
        out.append(dev.MAVLink_available_modes_message(total, i, standard, px4_custom_mode(mode),
                                                       0, name))
    return out


def current_mode(mode: str, intended: str) -> dev.MAVLink_current_mode_message:
    """CURRENT_MODE: the mode flown, and the one the user chose (they differ in a failsafe)."""
    return dev.MAVLink_current_mode_message(
        STANDARD_MODES.get(mode, dev.MAV_STANDARD_MODE_NON_STANDARD), px4_custom_mode(mode),
        px4_custom_mode(intended))


def available_modes_monitor() -> dev.MAVLink_available_modes_monitor_message:
    return dev.MAVLink_available_modes_monitor_message(MODES_SEQ)
