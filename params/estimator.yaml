# Estimation parameters (PX4 module.yaml layout): where the controllers' state comes from
# and the sensor estimator's settings (docs/estimation.md). PX4's names where PX4 has the
# param; SYS_EST_SRC is ours (PX4 always flies on its sensors).
module_name: estimator
parameters:
  - group: Estimator
    definitions:
      SYS_EST_SRC:
        description:
          short: Estimate source
          long: >-
            Where the controllers' attitude, position and velocity come from.
            1 Sensors (the default): the vehicle's own estimator on HIL_SENSOR
            (IMU, magnetometer, barometer) and HIL_GPS, as PX4 flies; the
            simulator serves its sensor mode (quad-sim's default). 0 State: the
            simulator's measured state (HIL_STATE_QUATERNION, truth plus the
            paper's noise model, §4.1) with the gyro of HIL_SENSOR, no filtering,
            with quad-sim --state (or a scenario with sensors: false): what
            quad-experiment paper, the SMESC campaigns, the Monte Carlo soak and
            the batch evaluator (PSO) fly. Taken at start-up and at a reboot.
        type: int32
        default: 1
        min: 0
        max: 1
        unit: ""
        decimal: 0
        increment: 1
        reboot_required: true
        values:
          0: State
          1: Sensors
      IMU_GYRO_CUTOFF:
        description:
          short: Low pass filter cutoff frequency for gyro
          long: >-
            Cutoff of the second-order Butterworth filter on the gyro rates the
            controllers see (not the estimator's attitude), as PX4's. With
            SYS_EST_SRC 1 only: the state source keeps the paper's unfiltered
            measurement. 0 disables the filter. PX4's default.
        type: float
        default: 40.0
        min: 0.0
        max: 500.0
        unit: Hz
        decimal: 1
        increment: 0.1
        reboot_required: true
      IMU_DGYRO_CUTOFF:
        description:
          short: Cutoff frequency for the D-term filter
          long: >-
            Cutoff of the second-order Butterworth filter on the D terms' input,
            after IMU_GYRO_CUTOFF: in this cascade the attitude loops' D terms act
            on the measured rate, which takes the role of PX4's rate-loop D-term
            filter. With SYS_EST_SRC 1 only. 0 disables the filter. PX4's default
            since v1.17 (30 Hz before).
        type: float
        default: 20.0
        min: 0.0
        max: 500.0
        unit: Hz
        decimal: 1
        increment: 0.1
        reboot_required: true
      EKF2_GPS_DELAY:
        description:
          short: GPS measurement delay relative to IMU measurements
          long: >-
            How late the GPS reports (its position and velocity are compared with
            the estimate of this long ago). The default is quad-sim's GPS latency
            (Gazebo's gps_delay); PX4's own default is 110 ms.
        type: float
        default: 120.0
        min: 0.0
        max: 300.0
        unit: ms
        decimal: 1
        increment: 1.0
        reboot_required: true
      EKF2_MAG_DECL:
        description:
          short: Magnetic declination
          long: >-
            Angle of the Earth's horizontal field east of true north, which the
            heading from the magnetometer is referred to. The default is PX4's
            World Magnetic Model value at the default home (PX4 SITL's, Zurich),
            the field quad-sim serves; PX4 looks it up from the GPS position.
            Set it for another home.
        type: float
        default: 3.4
        min: -180.0
        max: 180.0
        unit: deg
        decimal: 1
        increment: 0.1
        reboot_required: true
