# Altitude controller parameters (PX4 module.yaml layout).
# The altitude PID turns altitude error (m) into a vertical acceleration
# command (m/s^2). Gravity is added as feed-forward and the collective thrust
# is divided by the cosine of the tilt, so the gains do not change with
# vehicle mass or attitude.
# Default gains are a conservative baseline (stable; on the 5 m step the
# integral winds up during the climb and overshoots ~18 %):
# SMESC tunes them online from there (paper §4.1).
module_name: alt_control
parameters:
  - group: Altitude Control
    definitions:
      ALT_KP:
        description:
          short: Altitude P gain
          long: >-
            Vertical acceleration commanded per metre of altitude error
            (set-point minus estimate), in m/s^2 per m. Higher values hold
            height more stiffly and reach a new altitude faster. Too high a
            value gives bobbing up and down.
        type: float
        default: 4.0
        min: 0.0
        max: 20.0
        unit: 1/s^2
        decimal: 2
        increment: 0.1
      ALT_KI:
        description:
          short: Altitude I gain
          long: >-
            Vertical acceleration per metre-second of accumulated altitude
            error. The integral absorbs a steady thrust mismatch (a wrong
            hover-thrust estimate, mass change or battery sag) so the vehicle
            settles at the set-point instead of just below it. Too high a value
            gives slow overshoot; 0 turns the integral off.
        type: float
        default: 1.5
        min: 0.0
        max: 5.0
        unit: 1/s^3
        decimal: 2
        increment: 0.05
      ALT_KD:
        description:
          short: Altitude D gain
          long: >-
            Vertical acceleration per m/s of measured climb rate, opposing
            the motion. The derivative acts on the measured vertical velocity,
            not on the altitude error, so altitude set-point steps cause no
            kick. It damps the P term: raise it if the vehicle overshoots the
            target altitude, lower it if thrust gets noisy.
        type: float
        default: 4.0
        min: 0.0
        max: 15.0
        unit: 1/s
        decimal: 2
        increment: 0.1
      ALT_ACC_MAX:
        description:
          short: Altitude loop acceleration limit
          long: >-
            Limit on the vertical acceleration command produced by the
            altitude PID, before gravity feed-forward and tilt compensation
            are applied. It also bounds the integral term. It limits how hard
            the vehicle climbs or descends after a large altitude step.
        type: float
        default: 8.0
        min: 1.0
        max: 20.0
        unit: m/s^2
        decimal: 1
        increment: 0.5
