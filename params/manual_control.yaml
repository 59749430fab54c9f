# Stick flight parameters (PX4 module.yaml layout; names, meanings and defaults as PX4's
# mc_pos_control / flight task params). MANUAL_CONTROL is read as PX4 reads it; see
# autopilot/vehicle/manual_control.py.
module_name: manual_control
parameters:
  - group: Multicopter Position Control
    definitions:
      MPC_VEL_MANUAL:
        description:
          short: Maximum horizontal velocity setpoint in Position mode
          long: >-
            The horizontal speed full pitch/roll stick commands in POSCTL (the stick vector
            in the heading frame). It is also bounded by MPC_XY_VEL_MAX.
        type: float
        default: 10.0
        min: 0.5
        max: 20.0
        unit: m/s
        decimal: 1
        increment: 0.5
      MPC_MAN_TILT_MAX:
        description:
          short: Maximal tilt angle in Stabilized or Altitude mode
          long: >-
            The tilt full pitch/roll stick commands in ALTCTL and STABILIZED (the attitude
            loop's ATT_TILT_MAX still bounds it).
        type: float
        default: 35.0
        min: 1.0
        max: 85.0
        unit: deg
        decimal: 1
        increment: 1.0
      MPC_MAN_Y_MAX:
        description:
          short: Max manual yaw rate for Stabilized, Altitude, Position mode
          long: >-
            The yaw rate full yaw stick commands.
        type: float
        default: 150.0
        min: 0.0
        max: 400.0
        unit: deg/s
        decimal: 0
        increment: 10.0
      MPC_HOLD_DZ:
        description:
          short: Deadzone for sticks in manual piloted modes
          long: >-
            Around the centre of each stick that commands a velocity, climb rate or yaw rate,
            this fraction of its travel commands nothing, so a centred stick holds.
        type: float
        default: 0.1
        min: 0.0
        max: 1.0
        unit: ""
        decimal: 2
        increment: 0.01
      MPC_XY_MAN_EXPO:
        description:
          short: Manual position control stick exponential curve sensitivity
          long: >-
            0 is linear; 1 is a cubic: finer control near the centre of the pitch/roll sticks
            in POSCTL.
        type: float
        default: 0.6
        min: 0.0
        max: 1.0
        unit: ""
        decimal: 2
        increment: 0.01
      MPC_Z_MAN_EXPO:
        description:
          short: Manual control stick vertical exponential curve
          long: >-
            0 is linear; 1 is a cubic, for the throttle stick's climb rate in POSCTL and
            ALTCTL.
        type: float
        default: 0.6
        min: 0.0
        max: 1.0
        unit: ""
        decimal: 2
        increment: 0.01
      MPC_YAW_EXPO:
        description:
          short: Manual control stick yaw rotation exponential curve
          long: >-
            0 is linear; 1 is a cubic, for the yaw stick.
        type: float
        default: 0.6
        min: 0.0
        max: 1.0
        unit: ""
        decimal: 2
        increment: 0.01
      MPC_MANTHR_MIN:
        description:
          short: Minimum collective thrust in Stabilized mode
          long: >-
            The thrust, as a fraction of the full collective, of the throttle stick at its
            bottom in STABILIZED.
        type: float
        default: 0.08
        min: 0.0
        max: 1.0
        unit: norm
        decimal: 2
        increment: 0.01
      MPC_THR_MAX:
        description:
          short: Maximum collective thrust in Stabilized mode
          long: >-
            The thrust, as a fraction of the full collective, of the throttle stick at its
            top in STABILIZED (its centre is the hover thrust).
        type: float
        default: 1.0
        min: 0.0
        max: 1.0
        unit: norm
        decimal: 2
        increment: 0.01
