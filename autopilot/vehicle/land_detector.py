"""The land detector, as PX4's land_detector (mixed into
:class:`autopilot.vehicle.commander.Commander`, whose state it uses): landed when low and still;
while the vehicle is landing, COM_DISARM_LAND after touchdown it disarms."""

from __future__ import annotations

from autopilot.vehicle import manual_control as sticks_mod
from autopilot.vehicle.manual_control import STICK_MODES
from simlink.contract.px4 import (
    SEV_INFO,
)

LANDED_ALTITUDE_M = 0.08
LANDED_SPEED_M_S = 0.15


class LandDetector:
    """Mixed into :class:`~autopilot.vehicle.commander.Commander`, whose state it uses."""

    def landed(self) -> bool:
        est = self.estimate
        return (est is not None and est.altitude_m < LANDED_ALTITUDE_M
                and abs(est.velocity_ned_m_s[2]) < LANDED_SPEED_M_S)

    def _landing(self) -> bool:
        return (self.mode == "land" or (self.mode == "rtl" and self.rtl_phase == "land")
                or (self.mode == "mission" and self.mission_phase == "land")
                or (self.mode in STICK_MODES and self.sticks is not None
                    and sticks_mod.wants_descent(self._live_sticks(), self.mode,
                                                 self._param_values)))

    def _land_detector(self, t_us: int) -> None:
        if not self.landed():
            self._landed_since_us = None
            return
        if self._landed_since_us is None:
            self._landed_since_us = t_us
            self.report(SEV_INFO, "Landing detected")
        elif t_us - self._landed_since_us >= self._param("COM_DISARM_LAND") * 1e6:
            self._disarmed("Disarmed after landing")
