# Take off from the ground to 3 m, hold position, then move 2 m north and 1 m east.
# Exercises the ground plane and the 50 Hz x/y position loops.
name: takeoff-hold
description: Take off from the ground to 3 m, hold, then translate 2 m N / 1 m E
duration_s: 15.0
dt_s: 0.001
seed: 1
ground: true
airborne: false
auto_arm: true
setpoints:
  - {t_s: 0.0, mode: position, altitude_m: 3.0, north_m: 0.0, east_m: 0.0, yaw_deg: 0.0}
  - {t_s: 7.0, mode: position, altitude_m: 3.0, north_m: 2.0, east_m: 1.0, yaw_deg: 0.0}
