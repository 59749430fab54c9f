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
# once landed, the vehicle stays landed until it is clearly off the ground (PX4's land detector
# latches too, and releases on a climb): the estimate's noise at touchdown (barometer, vertical
# speed) must not flip "landed" between the ON_GROUND a ground station saw and its disarm
RELEASE_ALTITUDE_M = 0.25
RELEASE_SPEED_M_S = 0.4


class LandDetector:
    """Mixed into :class:`~autopilot.vehicle.commander.Commander`, whose state it uses."""

    _landed_latch = False

    def landed(self) -> bool:
        """Landed when low (< 8 cm) and still (< 0.15 m/s); then until higher than 25 cm or
        faster than 0.4 m/s vertically."""
        est = self.estimate
        if est is None:
            return False
        altitude, speed = est.altitude_m, abs(est.velocity_ned_m_s[2])
        if self._landed_latch:
            self._landed_latch = altitude < RELEASE_ALTITUDE_M and speed < RELEASE_SPEED_M_S
        else:
            self._landed_latch = altitude < LANDED_ALTITUDE_M and speed < LANDED_SPEED_M_S
        return self._landed_latch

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
