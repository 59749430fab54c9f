# The paper's comparative step experiment (§4.1-4.2, Tables 3-4, Figs. 6-8): paper-step
# without the disturbances (noise only), so rise/settling/overshoot describe the whole step
# response. paper-step (with the §4.3 disturbances) is the disturbance-rejection case (Fig. 9).
# The x/y loops are off (attitude mode), so the tilted vehicle drifts sideways, as in the paper.
name: paper-step-nodist
description: Paper step to z = 5 m and 5 deg roll/pitch/yaw, noise on, no disturbances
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
noise:
  position_m: 0.01
  attitude_deg: 0.1
