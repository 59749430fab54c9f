"""The controllers' low-pass filters, as PX4's ``mathlib`` has them. Pure: no I/O."""

from __future__ import annotations

import math


class Butterworth2:
    """PX4's ``math::LowPassFilter2p``: a second-order Butterworth low-pass, direct form II,
    its state set to the first sample's steady state (no start-up transient). ``cutoff_hz`` 0
    (or at or above Nyquist) passes the input through (``b0`` = 0 says so)."""

    def __init__(self, sample_hz: float, cutoff_hz: float):
        self.enabled = 0.0 < cutoff_hz < 0.5 * sample_hz
        if self.enabled:
            ohm = math.tan(math.pi * cutoff_hz / sample_hz)
            c = 1.0 + 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm
            self.b0 = ohm * ohm / c
            self.a1 = 2.0 * (ohm * ohm - 1.0) / c
            self.a2 = (1.0 - 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm) / c
        else:
            self.b0, self.a1, self.a2 = 0.0, 0.0, 0.0

    def steady_state(self, sample: float) -> float:
        """The delay-line value that outputs ``sample`` for a constant ``sample``."""
        return sample / (4.0 * self.b0) if self.enabled else 0.0

    def run(self, samples) -> list[float]:
        """The filter applied to ``samples`` from their first's steady state (for tests)."""
        if not self.enabled:
            return list(samples)
        d1 = d2 = self.steady_state(samples[0])
        out = []
        for x in samples:
            d0 = x - self.a1 * d1 - self.a2 * d2
            out.append(self.b0 * (d0 + 2.0 * d1 + d2))
            d1, d2 = d0, d1
        return out
