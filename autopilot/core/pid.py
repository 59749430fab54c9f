"""PID with derivative on measurement and saturation-aware anti-windup (docs/model.md).

:class:`Pid` is one loop on floats (the flight stack); :class:`BatchPid` the same algebra on
arrays (the batched closed loop of :mod:`autopilot.tuning.batch_eval`); :func:`reference_pid_step`
the readable version both are tested against (``tests/unit/test_equivalence.py``).

Pure: no clock, no I/O. ``update(measurement, setpoint, dt_s)`` returns the output; the
status record of the last update (P, I, D terms, error, saturation) is kept in ``status``
for telemetry and for SMESC, which read it rather than recompute it.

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

import numpy as np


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


def reference_pid_step(gains: PidGains, output_limit: float, integrator_limit: float,
                       integrator: float, err: float, measurement_rate: float, dt_s: float,
                       limit: bool = False) -> tuple[float, float, bool]:
    """One PID update written plainly (the reference of the fast paths): returns
    ``(output, new integrator, saturated)`` for error ``err`` and measured rate."""
    p_term = gains.kp * err
    d_term = -gains.kd * measurement_rate
    candidate = min(max(integrator + gains.ki * err * dt_s, -integrator_limit), integrator_limit)
    total = p_term + d_term + candidate
    saturated = abs(total) > output_limit
    if (limit or saturated) and abs(candidate) > abs(integrator):
        candidate = integrator          # anti-windup: the integrator may only shrink
    output = min(max(p_term + d_term + candidate, -output_limit), output_limit)
    return output, candidate, saturated or limit


def _full(value, shape) -> np.ndarray:
    """A contiguous float array of ``shape`` (same-shape operands are numpy's fastest path)."""
    return np.ascontiguousarray(np.broadcast_to(np.asarray(value, dtype=float), shape))


class BatchPid:
    """:class:`autopilot.core.pid.Pid` on arrays: every element is an independent loop.

    The loops' shape is that of the gains broadcast together (e.g. (k, N): k axes of N
    vehicles); limits broadcast to it. Same algebra in the same operation order as the scalar
    PID, so each element is bit-identical to a scalar ``Pid`` fed the same inputs: derivative
    on the measured rate, I term stored (bumpless gain changes), output clamped to ±limit,
    and AC_PID anti-windup -- while the output clamps or ``limit`` (the mixer's flag of the
    previous cycle) is set, the integrator may only shrink.

    ``update`` computes into preallocated buffers (the batch loop calls it every step): the
    array it returns is overwritten by the next call; copy it to keep it.
    """

    def __init__(self, kp, ki, kd, output_limit, integrator_limit=None):
        shape = np.broadcast_shapes(np.shape(kp), np.shape(ki), np.shape(kd))
        self.shape = shape
        self.kp = _full(kp, shape)
        self.ki = _full(ki, shape)
        self._neg_kd = -_full(kd, shape)
        self.output_limit = _full(output_limit, shape)
        if np.any(~(self.output_limit > 0.0)):
            raise ValueError("output_limit must be positive")
        self.integrator_limit = (self.output_limit.copy() if integrator_limit is None
                                 else _full(integrator_limit, shape))
        self._neg_lim = -self.output_limit
        self._neg_lim_i = -self.integrator_limit
        self.integrator = np.zeros(shape)
        self._candidate = np.empty(shape)
        self._err = np.empty(shape)
        self._p_d = np.empty(shape)
        self._tmp = np.empty(shape)
        self._tmp2 = np.empty(shape)
        self._out = np.empty(shape)
        self._sat = np.zeros(shape, dtype=bool)
        self._grow = np.empty(shape, dtype=bool)
        self._hold = np.empty(shape, dtype=bool)
        self._limit = False
        self._last_measurement = None

    @property
    def kd(self) -> np.ndarray:
        return -self._neg_kd

    @property
    def saturated(self) -> np.ndarray:
        """Output clamped or actuator limit reported on the last update (``PidStatus``)."""
        return self._sat | self._limit

    def reset(self, mask=None) -> None:
        """Forget history: every loop, or those where ``mask`` (broadcastable) is True."""
        if mask is None:
            self.integrator[...] = 0.0
            self._last_measurement = None
        else:
            np.copyto(self.integrator, 0.0, where=np.broadcast_to(mask, self.shape))

    def update(self, measurement, setpoint, dt_s: float, measurement_rate=None, limit=False,
               error=None) -> np.ndarray:
        """Advance every loop by ``dt_s``; returns the clamped outputs (see ``Pid.update``)."""
        mul, add = np.multiply, np.add
        if error is None:
            error = np.subtract(setpoint, measurement, self._err)
        if measurement_rate is None:
            last = self._last_measurement
            measurement_rate = (np.zeros(self.shape) if last is None
                                else (measurement - last) / dt_s)
            self._last_measurement = np.array(measurement, dtype=float, copy=True)
        p_d, tmp, cand = self._p_d, self._tmp, self._candidate
        mul(self.kp, error, p_d)                          # P = Kp e
        mul(self._neg_kd, measurement_rate, tmp)          # D = −Kd ẏ
        add(p_d, tmp, p_d)
        mul(self.ki, error, cand)                         # I + Ki e dt, clamped
        mul(cand, dt_s, cand)
        add(self.integrator, cand, cand)
        np.maximum(cand, self._neg_lim_i, out=cand)
        np.minimum(cand, self.integrator_limit, out=cand)
        add(p_d, cand, tmp)                               # would the output clamp?
        np.abs(tmp, tmp)
        np.greater(tmp, self.output_limit, self._sat)
        np.abs(cand, tmp)                                 # anti-windup: only shrink while
        np.abs(self.integrator, self._tmp2)               # clamped or the mixer saturated
        np.greater(tmp, self._tmp2, self._grow)
        np.logical_or(self._sat, limit, self._hold)
        np.logical_and(self._hold, self._grow, self._hold)
        np.copyto(cand, self.integrator, where=self._hold)
        self._candidate, self.integrator = self.integrator, cand
        self._limit = limit
        out = self._out
        add(p_d, cand, out)
        np.maximum(out, self._neg_lim, out=out)
        np.minimum(out, self.output_limit, out=out)
        return out
