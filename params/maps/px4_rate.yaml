# quad-tune smesc map for PX4's multicopter rate controller (mc_rate_control) and the
# vertical velocity loop of mc_pos_control. An EXAMPLE: it has NOT been tried against PX4
# here (our SITL exposes the native map's params only); check the names and ranges against
# your PX4 version's parameter reference before flying it.
#
# The excitation is the same as with the native map: attitude steps (roll, pitch, yaw) by
# SET_ATTITUDE_TARGET and altitude steps by SET_POSITION_TARGET_LOCAL_NED, in OFFBOARD; the
# cost is the attitude / altitude tracking error from ATTITUDE and LOCAL_POSITION_NED. The
# rate loop is what shapes an attitude step's response in PX4 (the attitude loop there is a
# P-only MC_ROLL_P), so its P, I and D are what is tuned.
#
# Format: per axis, the three params (P, I, D, in that order) and a [low, high] bound each,
# 0 < low < high (SMESC tunes log-gains). The bounds below sit inside PX4's documented
# ranges. PX4 ships MC_YAWRATE_D = 0 and MPC_Z_VEL_D_ACC = 0: a zero gain is outside any
# log-scale bound, so quad-tune refuses to start until you set them to a small positive
# value inside the bounds (e.g. 0.001 and 0.05), or drop those axes with --axes.
name: px4-rate
description: PX4 rate loops (MC_*RATE_P/I/D) and vertical velocity loop (MPC_Z_VEL_*_ACC)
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
