# What SMESC tunes on: hover at 5 m in attitude mode with the paper's sensor noise and a
# gust train shaped like the paper's §4.3 disturbances (0.1 s, ~8 % of the nominal inputs),
# one per 2 s SMESC window, 1.5 s into it. The tuner adds its own square-wave excitation
# (SMESC_EXC_ATT / SMESC_EXC_ALT: one step at the start of each window, up, then back), so
# each window is a small paper-step: set-point tracking *and* disturbance rejection are in the cost, as in the
# paper's ISE that PSO minimizes. The gust timing assumes SMESC_WIN_T = 2 s from t = 0.
name: smesc-tune
description: Hover at 5 m for 60 s, paper noise, a gust per 2 s window; SMESC excites and adapts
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
disturbances:
  - {t_s: 1.5, duration_s: 0.1, repeat_s: 2.0, thrust_n: 0.8, roll_nm: 0.1, pitch_nm: 0.1, yaw_nm: 0.02}
noise:
  position_m: 0.01
  attitude_deg: 0.1
