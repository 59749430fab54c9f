# quad-tune smesc map for PX4's multicopter rate controller (mc_rate_control) and the
# vertical velocity loop of mc_pos_control (PX4 v1.16 names). Tried against a scripted
# PX4-like peer in CI (autopilot/testing/px4_gcs_peer.py) -- not yet against a real PX4 here; check the
# names and ranges against your PX4 version's parameter reference before flying it.
#
# Excitation: attitude steps (SET_ATTITUDE_TARGET, each with the tuner's own thrust: PX4
# flies an ignored thrust as zero), the cost on ATTITUDE's angles. Body-rate steps (attitude
# ignored, the cost on the body rates: ``excitation: rate``) were measured against them on the
# scripted PX4-like peer (tools/px4_excitation_study.py, docs/ground_tuner.md, "Excitation"):
# attitude steps gave the better attitude response on every axis and seed with less motor
# noise, and keep the attitude held by PX4 if the link stalls. Altitude is tuned in a session
# of its own (--axes altitude): position set-points only, PX4's own altitude loop, the cost on
# LOCAL_POSITION_NED.
#
# Format: per axis, the three params (P, I, D, in that order) and a [low, high] bound each,
# 0 < low < high (SMESC tunes log-gains). A gain that is 0 on the vehicle is held at 0:
# PX4 ships MC_YAWRATE_D = 0 and MPC_Z_VEL_D_ACC = 0, and a session tunes those axes on P and
# I without any hand edit. Bounds: inside PX4's documented ranges (MC_ROLLRATE_P <= 0.5,
# MC_PITCHRATE_P and MC_YAWRATE_P <= 0.6, MC_ROLLRATE_D <= 0.01); the session also keeps each
# gain within SMESC_SPAN of where it started. Revisited for issue 19 (real PX4: P on its upper
# bounds, roll D on its lower one): P reaches PX4's documented maximum on the peer too, with
# either excitation -- kept there, a tuner does not leave the vendor's range (the peer lacks the
# noise, delay and saturation that bound P on a real vehicle); D does not pin on the peer
# (0.0035-0.0055), its bounds are kept; I reaches 0.6 on the peer, kept (<1 % of cost beyond).
name: px4-rate
description: PX4 rate loops (MC_*RATE_P/I/D) and vertical velocity loop (MPC_Z_VEL_*_ACC)
autopilot: px4
excitation: attitude
default_axes: [roll, pitch, yaw]
# Yaw in a phase of its own (each phase flies --duration): PX4 none_iris's allocation
# (CA_ROTOR*: front arms 0.245 m, rear 0.1875 m) turns a yaw torque into a roll torque on a
# frame of other geometry (-0.47 of roll's unit on quad-sim's square X, -0.36 on Gazebo's
# iris), so yaw steps inside roll windows tripped roll's excursion guard: against PX4
# none_iris in quad-sim, 18 of 23 roll windows discarded and roll left untuned in one phase
# (docs/px4_sim.md, "Tuning"); tests/sitl/test_px4_peer_tuner.py reproduces it on the peer.
phases: [[roll, pitch], [yaw]]
axes:
  roll:
    params: [MC_ROLLRATE_P, MC_ROLLRATE_I, MC_ROLLRATE_D]
    bounds: [[0.05, 0.5], [0.02, 0.6], [0.0005, 0.01]]
  pitch:
    params: [MC_PITCHRATE_P, MC_PITCHRATE_I, MC_PITCHRATE_D]
    bounds: [[0.05, 0.6], [0.02, 0.6], [0.0005, 0.01]]
  yaw:
    params: [MC_YAWRATE_P, MC_YAWRATE_I, MC_YAWRATE_D]
    bounds: [[0.05, 0.6], [0.01, 0.6], [0.0005, 0.05]]
  altitude:
    params: [MPC_Z_VEL_P_ACC, MPC_Z_VEL_I_ACC, MPC_Z_VEL_D_ACC]
    bounds: [[2.0, 15.0], [0.2, 3.0], [0.01, 2.0]]
