"""Names of the params that several modules read, defined once.

The controller (:mod:`autopilot.core.control`), the SMESC autotuner
(:mod:`autopilot.vehicle.autotune`), the batch kernels and PSO (:mod:`autopilot.tuning`)
all read the PID gains by these names. Every name here, and every other param-name
literal under ``autopilot/``, is checked against the declarations in ``params/*.yaml`` by
``tests/unit/test_param_names.py``.
"""

from __future__ import annotations

__all__ = ["GAIN_PARAMS", "POS_GAIN_PARAMS", "ATT_TILT_MAX", "ALT_ACC_MAX"]

#: (Kp, Ki, Kd) param names of each tuned loop, in the tuner's axis order
GAIN_PARAMS: dict[str, tuple[str, str, str]] = {
    "roll": ("ATT_ROLL_KP", "ATT_ROLL_KI", "ATT_ROLL_KD"),
    "pitch": ("ATT_PITCH_KP", "ATT_PITCH_KI", "ATT_PITCH_KD"),
    "yaw": ("ATT_YAW_KP", "ATT_YAW_KI", "ATT_YAW_KD"),
    "altitude": ("ALT_KP", "ALT_KI", "ALT_KD"),
}
#: (Kp, Ki, Kd) of the horizontal position loop (not tuned online)
POS_GAIN_PARAMS: tuple[str, str, str] = ("POS_KP", "POS_KI", "POS_KD")

#: tilt limit of the attitude set-point, degrees
ATT_TILT_MAX = "ATT_TILT_MAX"
#: vertical acceleration limit of the altitude loop, m/s²
ALT_ACC_MAX = "ALT_ACC_MAX"
