"""A simulated battery for the SITL, as PX4 SITL's battery_simulator (issue 13). Pure.

PX4's simulator drains the charge linearly over SIM_BAT_DRAIN seconds while armed and stops
at SIM_BAT_MIN_PCT. Here the drain follows the thrust (the only load a quadrotor's battery
sees): at hover thrust it takes SIM_BAT_DRAIN seconds to empty, twice the thrust drains twice
as fast, disarmed nothing drains. Voltage is linear in the charge between PX4's default empty
and full cell voltages (BAT1_V_EMPTY 3.5 V, BAT1_V_CHARGED 4.05 V) for a 4-cell pack; there
is no current sensor (PX4 SITL reports −1 too: a pack drained in a minute would draw hundreds
of amperes). The battery never affects the flight: it is telemetry and the low-battery
failsafe's input.
"""

from __future__ import annotations

from typing import NamedTuple

CELLS = 4
CELL_EMPTY_V = 3.5
CELL_FULL_V = 4.05


class BatteryState(NamedTuple):
    remaining: float          # 0..1
    voltage_v: float


class SimulatedBattery:
    def __init__(self):
        self.remaining = 1.0

    def update(self, dt_s: float, thrust_over_hover: float, armed: bool, drain_s: float,
               min_remaining: float) -> None:
        """One step: ``thrust_over_hover`` is the collective thrust over the hover thrust."""
        if armed and self.remaining > min_remaining:
            drained = dt_s * max(thrust_over_hover, 0.0) / drain_s
            self.remaining = max(self.remaining - drained, min_remaining)

    @property
    def state(self) -> BatteryState:
        voltage = CELLS * (CELL_EMPTY_V + (CELL_FULL_V - CELL_EMPTY_V) * self.remaining)
        return BatteryState(self.remaining, voltage)
