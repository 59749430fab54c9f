# The paper's step experiment (§4.1, §4.3): from the zero initial state, step to
# altitude 5 m and roll = pitch = yaw = 5 deg at t = 0, with measurement noise
# (position 1 cm, attitude 0.1 deg) and impulse-like input disturbances at 2, 4 and 6 s,
# 0.1 s long, ~8 % of the nominal inputs (thrust m g = 9.81 N; roll/pitch torque of one
# rotor at full thrust, l T_max = 1.23 N m; yaw torque 0.235 N m).
# The x/y loops are off (attitude mode), so the tilted vehicle drifts sideways, as in the paper.
name: paper-step
description: Paper step to z = 5 m and 5 deg roll/pitch/yaw, disturbances at 2/4/6 s, noise on
duration_s: 10.0
dt_s: 0.001
seed: 1
ground: false
airborne: true
auto_arm: true
initial:
  position_ned_m: [0.0, 0.0, 0.0]
  euler_deg: [0.0, 0.0, 0.0]
setpoints:
  - {t_s: 0.0, mode: attitude, altitude_m: 5.0, roll_deg: 5.0, pitch_deg: 5.0, yaw_deg: 5.0}
disturbances:
  - {t_s: 2.0, duration_s: 0.1, thrust_n: 0.8, roll_nm: 0.1, pitch_nm: 0.1, yaw_nm: 0.02}
  - {t_s: 4.0, duration_s: 0.1, thrust_n: -0.8, roll_nm: -0.1, pitch_nm: -0.1, yaw_nm: -0.02}
  - {t_s: 6.0, duration_s: 0.1, thrust_n: 0.8, roll_nm: 0.1, pitch_nm: 0.1, yaw_nm: 0.02}
noise:
  position_m: 0.01
  attitude_deg: 0.1
