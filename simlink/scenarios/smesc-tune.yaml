# What SMESC tunes on: a minute of hover at 5 m in attitude mode with the paper's sensor
# noise, in calm air. The tuner adds its own excitation (SMESC_EXC_ATT / SMESC_EXC_ALT: one
# step per window and axis, the axes staggered), so every window is a small step response
# of one axis: the response the paper's Table 4 judges. No gust train: a 0.1 s gust of the
# paper's size moves the attitude about as much as the 5 deg excitation step, so a gust in a
# window would make its cost a gust-rejection score (measured: roll J 8.4x between the
# default and PSO gains with gusts, 2.65x without, against 2.63x on paper-step-nodist).
name: smesc-tune
description: Hover at 5 m for 60 s, paper noise, calm air; SMESC excites and adapts
duration_s: 60.0
dt_s: 0.001
seed: 11
ground: false
airborne: true
auto_arm: true
initial:
  position_ned_m: [0.0, 0.0, -5.0]
  euler_deg: [0.0, 0.0, 0.0]
setpoints:
  - {t_s: 0.0, mode: attitude, altitude_m: 5.0, roll_deg: 0.0, pitch_deg: 0.0, yaw_deg: 0.0}
noise:
  position_m: 0.01
  attitude_deg: 0.1
