# Attitude controller parameters (PX4 module.yaml layout).
# The attitude PIDs turn angle error (rad) into body torque (N m). The
# derivative term acts on the measured angular rate, not on the
# error, so a step in the set-point produces no derivative kick.
# Default gains are a conservative baseline that SMESC tunes online from (paper §4.1):
# well inside the phase-margin bounds (roll/pitch: about 45 deg at Kp 1, Kd 0.15) and stiff
# enough to survive a sudden 30 % loss of one motor in hover (measured in-process, smesc-tune,
# loss at 5 s: max tilt 15 deg; the earlier 0.25/0.05/0.05 tipped over to 87 deg and fell).
module_name: att_control
parameters:
  - group: Attitude Control
    definitions:
      ATT_ROLL_KP:
        description:
          short: Roll angle P gain
          long: >-
            Body roll torque commanded per radian of roll-angle error
            (set-point minus estimate). Higher values make roll track its
            set-point faster and hold it more stiffly. Too high a value gives
            a fast roll oscillation; too low a value gives a sluggish vehicle
            that drifts under disturbances.
        type: float
        default: 1.0
        min: 0.0
        max: 5.0
        unit: N m/rad
        decimal: 3
        increment: 0.005
      ATT_ROLL_KI:
        description:
          short: Roll angle I gain
          long: >-
            Body roll torque per radian-second of accumulated roll-angle
            error. The integral removes steady roll offsets, such as those from
            an off-centre centre of gravity or mismatched motors. Too high a
            value gives slow overshoot and wobble after manoeuvres; 0 turns the
            integral off.
        type: float
        default: 0.2
        min: 0.0
        max: 0.5
        unit: N m/(rad s)
        decimal: 3
        increment: 0.005
      ATT_ROLL_KD:
        description:
          short: Roll rate damping (D) gain
          long: >-
            Body roll torque per rad/s of measured roll rate, opposing the
            motion. The derivative acts on the measured angular rate,
            not on the angle error, so set-point steps cause no torque kick.
            It damps the P term: raise it if roll overshoots, lower it if the
            motors get noisy or hot from amplified rate-sensor noise.
        type: float
        default: 0.15
        min: 0.0
        max: 0.6
        unit: N m s/rad
        decimal: 3
        increment: 0.005
      ATT_PITCH_KP:
        description:
          short: Pitch angle P gain
          long: >-
            Body pitch torque commanded per radian of pitch-angle error
            (set-point minus estimate). Higher values make pitch track its
            set-point faster and hold it more stiffly. Too high a value gives
            a fast pitch oscillation; too low a value gives a sluggish vehicle
            that drifts under disturbances.
        type: float
        default: 1.0
        min: 0.0
        max: 5.0
        unit: N m/rad
        decimal: 3
        increment: 0.005
      ATT_PITCH_KI:
        description:
          short: Pitch angle I gain
          long: >-
            Body pitch torque per radian-second of accumulated pitch-angle
            error. The integral removes steady pitch offsets, such as those
            from an off-centre centre of gravity or mismatched motors. Too high
            a value gives slow overshoot and wobble after manoeuvres; 0 turns
            the integral off.
        type: float
        default: 0.2
        min: 0.0
        max: 0.5
        unit: N m/(rad s)
        decimal: 3
        increment: 0.005
      ATT_PITCH_KD:
        description:
          short: Pitch rate damping (D) gain
          long: >-
            Body pitch torque per rad/s of measured pitch rate, opposing the
            motion. The derivative acts on the measured angular rate,
            not on the angle error, so set-point steps cause no torque kick.
            It damps the P term: raise it if pitch overshoots, lower it if the
            motors get noisy or hot from amplified rate-sensor noise.
        type: float
        default: 0.15
        min: 0.0
        max: 0.6
        unit: N m s/rad
        decimal: 3
        increment: 0.005
      ATT_YAW_KP:
        description:
          short: Yaw angle P gain
          long: >-
            Body yaw torque commanded per radian of heading error (set-point
            minus estimate). Yaw torque comes only from the rotors' drag
            reaction, so yaw authority is much weaker than roll and pitch and
            the gains are lower. Too high a value saturates the mixer and
            costs roll/pitch authority.
        type: float
        default: 0.15
        min: 0.0
        max: 8.0
        unit: N m/rad
        decimal: 3
        increment: 0.005
      ATT_YAW_KI:
        description:
          short: Yaw angle I gain
          long: >-
            Body yaw torque per radian-second of accumulated heading error.
            The integral removes a steady heading offset, for example from
            motors whose drag torques do not cancel. Too high a value gives a
            slow heading overshoot; 0 turns the integral off.
        type: float
        default: 0.02
        min: 0.0
        max: 0.2
        unit: N m/(rad s)
        decimal: 3
        increment: 0.001
      ATT_YAW_KD:
        description:
          short: Yaw rate damping (D) gain
          long: >-
            Body yaw torque per rad/s of measured yaw rate, opposing the
            motion. The derivative acts on the measured angular rate,
            not on the heading error, so heading set-point steps cause no
            torque kick. Raise it if heading overshoots.
        type: float
        default: 0.06
        min: 0.0
        max: 1.0
        unit: N m s/rad
        decimal: 3
        increment: 0.005
      ATT_TILT_MAX:
        description:
          short: Maximum roll/pitch set-point
          long: >-
            Limit applied to the roll and pitch angle set-points given to
            the attitude controller, for example by the position loop. This
            also limits horizontal acceleration. The altitude loop
            divides thrust by the cosine of the tilt to hold height, so steep
            tilts leave little thrust margin for climbing.
        type: float
        default: 35.0
        min: 5.0
        max: 80.0
        unit: deg
        decimal: 1
        increment: 1.0
