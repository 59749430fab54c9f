# Battery and its simulation (PX4 module.yaml layout; PX4's battery and SITL names).
module_name: battery
parameters:
  - group: Battery Calibration
    definitions:
      BAT_LOW_THR:
        description:
          short: Low threshold
          long: >-
            Remaining charge (fraction) below which the battery is low: a warning
            (STATUSTEXT), as PX4.
        type: float
        default: 0.15
        min: 0.12
        max: 0.5
        unit: norm
        decimal: 2
        increment: 0.01
      BAT_CRIT_THR:
        description:
          short: Critical threshold
          long: >-
            Remaining charge below which the battery is critical: COM_LOW_BAT_ACT is
            taken, and arming is refused.
        type: float
        default: 0.07
        min: 0.05
        max: 0.25
        unit: norm
        decimal: 2
        increment: 0.01
      BAT_EMERGEN_THR:
        description:
          short: Emergency threshold
          long: >-
            Remaining charge below which the battery is at emergency level: with
            COM_LOW_BAT_ACT = 3 the vehicle lands where it is.
        type: float
        default: 0.05
        min: 0.03
        max: 0.1
        unit: norm
        decimal: 2
        increment: 0.01
  - group: SITL
    definitions:
      SIM_BAT_DRAIN:
        description:
          short: Simulator battery drain interval
          long: >-
            Time the simulated battery takes to empty at hover thrust while armed
            (PX4 SITL's drains over this time whatever the thrust; here the drain
            follows the thrust). Disarmed it does not drain.
        type: float
        default: 60.0
        min: 1.0
        max: 86400.0
        unit: s
        decimal: 1
        increment: 1.0
      SIM_BAT_MIN_PCT:
        description:
          short: Simulator battery minimal percentage
          long: >-
            The simulated battery stops draining at this charge, as PX4 SITL's: with
            the default 50 % a long flight never reaches the low-battery failsafe. Set
            it lower to test the failsafe.
        type: float
        default: 50.0
        min: 0.0
        max: 100.0
        unit: "%"
        decimal: 1
        increment: 0.1
