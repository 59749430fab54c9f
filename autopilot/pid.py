"""PID with derivative on measurement and saturation-aware anti-windup (SPEC §5).

Pure: no clock, no I/O. ``update(measurement, setpoint, dt_s)`` returns the output; the
status record of the last update (P, I, D terms, error, saturation) is kept in ``status``
for telemetry and for SMESC, which read it rather than recompute it (STYLE §6).

Design notes
------------
* Derivative on measurement (paper ref. [17]): D = −Kd·ẏ, so a set-point step does not
  kick the output. When the caller has a measured rate (gyro, velocity) it passes it as
  ``measurement_rate``; otherwise ẏ is the finite difference of the measurement.
* The integrator stores the I *term* (Ki·∫e), not ∫e, so a change of Ki at run time does
  not bump the output (bumpless gain changes are what make online tuning safe).
* Anti-windup as ArduPilot's AC_PID: when the output is clamped, or the caller reports the
  actuator saturated (``limit=True``, from the mixer), the integrator may only shrink.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple


@dataclass(frozen=True)
class PidGains:
    kp: float
    ki: float
    kd: float


class PidStatus(NamedTuple):
    """Terms of the last update, output units except ``error``."""

    error: float = 0.0
    p_term: float = 0.0
    i_term: float = 0.0
    d_term: float = 0.0
    output: float = 0.0
    saturated: bool = False


class Pid:
    """One SISO loop: u = Kp e + Ki ∫e dt − Kd ẏ, clamped to ±``output_limit``."""

    def __init__(self, gains: PidGains, output_limit: float = math.inf,
                 integrator_limit: float | None = None):
        if output_limit <= 0.0:
            raise ValueError(f"output_limit must be positive, got {output_limit}")
        self.gains = gains
        self.output_limit = output_limit
        self.integrator_limit = output_limit if integrator_limit is None else integrator_limit
        self._integrator = 0.0
        self._last_measurement: float | None = None
        self._terms: tuple = PidStatus()   # the last update's terms (PidStatus's order)

    def reset(self, integrator: float = 0.0) -> None:
        """Forget history (after a simulator restart, on arming)."""
        self._integrator = integrator
        self._last_measurement = None
        self._terms = PidStatus()

    @property
    def status(self) -> PidStatus:
        """Terms of the last update. Built on demand: the loop runs every step on the
        lockstep's critical path and keeps a plain tuple; telemetry and SMESC read this
        off it."""
        return PidStatus._make(self._terms)

    @property
    def last_error(self) -> float:
        """``status.error``, read without building the record."""
        return self._terms[0]

    @property
    def integrator(self) -> float:
        return self._integrator

    def update(self, measurement: float, setpoint: float, dt_s: float,
               measurement_rate: float | None = None, limit: bool = False,
               error: float | None = None) -> float:
        """Advance the loop by ``dt_s`` and return the clamped output.

        Parameters
        ----------
        measurement, setpoint : same unit
        dt_s : time since the last update, > 0
        measurement_rate : measured derivative of the measurement (preferred for D)
        limit : the actuator downstream saturated on the last cycle (anti-windup)
        error : the tracking error, when it is not ``setpoint − measurement`` (wrapped yaw)
        """
        gains = self.gains
        err = setpoint - measurement if error is None else error
        if measurement_rate is None:
            last = self._last_measurement
            measurement_rate = 0.0 if last is None else (measurement - last) / dt_s
        self._last_measurement = measurement

        p_term = gains.kp * err
        d_term = -gains.kd * measurement_rate
        unclamped_without_i = p_term + d_term

        candidate = self._integrator + gains.ki * err * dt_s
        lim_i = self.integrator_limit
        candidate = lim_i if candidate > lim_i else (-lim_i if candidate < -lim_i else candidate)
        lim = self.output_limit
        total = unclamped_without_i + candidate
        saturated = total > lim or total < -lim
        if (limit or saturated) and abs(candidate) > abs(self._integrator):
            candidate = self._integrator  # only allowed to shrink while saturated
        self._integrator = candidate

        output = unclamped_without_i + candidate
        output = lim if output > lim else (-lim if output < -lim else output)
        self._terms = (err, p_term, candidate, d_term, output, saturated or limit)
        return output
