# What `quad-sitl --keep-running` starts without a scenario, like PX4's `make px4_sitl`:
# the vehicle on the ground, disarmed, waiting for a ground station to arm and fly it.
name: ground-idle
description: On the ground, disarmed, waiting for a ground station
duration_s: 1.0
dt_s: 0.001
seed: 1
ground: true
airborne: false
auto_arm: false
setpoints: []
