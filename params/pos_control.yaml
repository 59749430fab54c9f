# Horizontal position controller parameters (PX4 module.yaml layout).
# The position PID runs at 50 Hz and turns horizontal position error (m) into
# roll and pitch set-points (rad) for the attitude controller, limited by
# ATT_TILT_MAX. The same gains apply to both horizontal axes.
# Default gains are a conservative baseline (stable, some overshoot, slow integral):
# SMESC tunes them online from there (paper §4.1).
module_name: pos_control
parameters:
  - group: Position Control
    definitions:
      POS_KP:
        description:
          short: Horizontal position P gain
          long: >-
            Roll/pitch set-point per metre of horizontal position error, in
            rad/m. The same gain applies on both axes. Higher values pull the
            vehicle back to its set-point harder. Too high a value gives a
            slow horizontal oscillation, since the attitude loop must tilt the
            vehicle before it accelerates.
        type: float
        default: 0.08
        min: 0.0
        max: 0.8
        unit: rad/m
        decimal: 3
        increment: 0.005
      POS_KI:
        description:
          short: Horizontal position I gain
          long: >-
            Roll/pitch set-point per metre-second of accumulated horizontal
            position error. It removes a steady position offset, for example
            under a constant wind. 0 (the default) turns the integral off.
        type: float
        default: 0.0
        min: 0.0
        max: 0.2
        unit: rad/(m s)
        decimal: 3
        increment: 0.001
      POS_KD:
        description:
          short: Horizontal position D gain
          long: >-
            Roll/pitch set-point per m/s of measured horizontal velocity,
            opposing the motion. The derivative acts on the measured velocity,
            not on the position error, so position set-point steps cause no
            kick. It damps the P term: raise it if the vehicle overshoots its
            position set-point, lower it if the attitude set-points get
            jittery.
        type: float
        default: 0.12
        min: 0.0
        max: 1.2
        unit: rad s/m
        decimal: 3
        increment: 0.005
      MPC_XY_VEL_MAX:
        description:
          short: Maximum horizontal velocity
          long: >-
            Limit on the horizontal speed of an offboard velocity set-point (the
            norm of north and east; a faster request is scaled down in its
            direction), as PX4's position controller constrains it.
        type: float
        default: 12.0
        min: 0.5
        max: 20.0
        unit: m/s
        decimal: 1
        increment: 0.5
      MPC_Z_VEL_MAX_UP:
        description:
          short: Maximum ascent velocity
          long: >-
            Limit on the climb rate of an offboard velocity set-point.
        type: float
        default: 3.0
        min: 0.5
        max: 8.0
        unit: m/s
        decimal: 1
        increment: 0.1
      MPC_Z_VEL_MAX_DN:
        description:
          short: Maximum descent velocity
          long: >-
            Limit on the descent rate of an offboard velocity set-point.
        type: float
        default: 1.5
        min: 0.5
        max: 4.0
        unit: m/s
        decimal: 1
        increment: 0.1
      MPC_XY_CRUISE:
        description:
          short: Default horizontal velocity in autonomous modes
          long: >-
            Ground speed of the navigator's flights: reposition (MAV_CMD_DO_REPOSITION,
            "go to location") and return. MAV_CMD_DO_CHANGE_SPEED (or a reposition's
            ground speed) overrides it until the vehicle disarms.
        type: float
        default: 5.0
        min: 0.5
        max: 20.0
        unit: m/s
        decimal: 1
        increment: 0.5
