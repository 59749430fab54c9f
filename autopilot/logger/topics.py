"""What the flight log holds: PX4's uORB topic and field names where PX4 has them
(PX4-Autopilot ``msg/*.msg``), each a subset of PX4's fields, plus our ``smesc_status``.

Flight Review, PlotJuggler and pyulog find the topics they plot under these names. Frames
and units are PX4's: NED world, FRD body, quaternions (w, x, y, z) from body to world,
metres, m/s, rad, rad/s; NaN where PX4 logs NaN (a set-point that controls nothing on that
axis). ``smesc_status`` is ours: per axis (roll, pitch, yaw, altitude, in that order) the
gains in effect and SMESC's last window (spec §6).
"""

from __future__ import annotations

from autopilot.logger.ulog import Topic

_STAMP = ("uint64_t", "timestamp")
_SAMPLE = ("uint64_t", "timestamp_sample")      # the sim frame the values come from

#: body attitude (msg/versioned/VehicleAttitude.msg)
VEHICLE_ATTITUDE = Topic("vehicle_attitude", (_STAMP, _SAMPLE, ("float[4]", "q")))
#: the attitude the cascade flies to, and its collective thrust, normalized
#: (msg/versioned/VehicleAttitudeSetpoint.msg)
VEHICLE_ATTITUDE_SETPOINT = Topic("vehicle_attitude_setpoint", (
    _STAMP, ("float", "yaw_sp_move_rate"), ("float[4]", "q_d"), ("float[3]", "thrust_body")))
#: body rates from the gyro (msg/versioned/VehicleAngularVelocity.msg)
VEHICLE_ANGULAR_VELOCITY = Topic("vehicle_angular_velocity", (_STAMP, _SAMPLE, ("float[3]", "xyz")))
#: the body rates the angle loops' derivative terms track (msg/versioned/VehicleRatesSetpoint.msg)
VEHICLE_RATES_SETPOINT = Topic("vehicle_rates_setpoint", (
    _STAMP, ("float", "roll"), ("float", "pitch"), ("float", "yaw"), ("float[3]", "thrust_body")))
#: the motor commands sent to the simulator, [0, 1] (msg/ActuatorOutputs.msg)
ACTUATOR_OUTPUTS = Topic("actuator_outputs", (
    _STAMP, ("uint32_t", "noutputs"), ("float[16]", "output")))
#: the same, as PX4's control allocation publishes them (msg/versioned/ActuatorMotors.msg)
ACTUATOR_MOTORS = Topic("actuator_motors", (
    _STAMP, _SAMPLE, ("uint16_t", "reversible_flags"), ("float[12]", "control")))
#: the position estimate in the local NED frame around home (msg/versioned/VehicleLocalPosition.msg)
VEHICLE_LOCAL_POSITION = Topic("vehicle_local_position", (
    _STAMP, _SAMPLE, ("float", "x"), ("float", "y"), ("float", "z"), ("float", "vx"),
    ("float", "vy"), ("float", "vz"), ("float", "heading"), ("double", "ref_lat"),
    ("double", "ref_lon"), ("float", "ref_alt"), ("bool", "xy_valid"), ("bool", "z_valid"),
    ("bool", "v_xy_valid"), ("bool", "v_z_valid"), ("bool", "xy_global"), ("bool", "z_global")))
#: the position / velocity / yaw set-point flown (msg/VehicleLocalPositionSetpoint.msg)
VEHICLE_LOCAL_POSITION_SETPOINT = Topic("vehicle_local_position_setpoint", (
    _STAMP, ("float", "x"), ("float", "y"), ("float", "z"), ("float", "vx"), ("float", "vy"),
    ("float", "vz"), ("float", "yaw"), ("float", "yawspeed")))
#: the position estimate, WGS-84 (msg/versioned/VehicleGlobalPosition.msg): Flight Review's map
VEHICLE_GLOBAL_POSITION = Topic("vehicle_global_position", (
    _STAMP, _SAMPLE, ("double", "lat"), ("double", "lon"), ("float", "alt"),
    ("bool", "lat_lon_valid"), ("bool", "alt_valid")))
#: the simulated battery (msg/versioned/BatteryStatus.msg; no current sensor: −1, as PX4 SITL)
BATTERY_STATUS = Topic("battery_status", (
    _STAMP, ("float", "voltage_v"), ("float", "current_a"), ("float", "discharged_mah"),
    ("float", "remaining"), ("uint8_t", "cell_count"), ("bool", "connected"), ("uint8_t", "id"),
    ("uint8_t", "warning")))
#: arming and navigation state (msg/versioned/VehicleStatus.msg)
VEHICLE_STATUS = Topic("vehicle_status", (
    _STAMP, ("uint64_t", "armed_time"), ("uint64_t", "nav_state_timestamp"),
    ("uint8_t", "arming_state"), ("uint8_t", "nav_state"), ("uint8_t", "nav_state_user_intention"),
    ("bool", "failsafe"), ("uint8_t", "vehicle_type"), ("bool", "is_vtol"),
    ("uint8_t", "system_type"), ("uint8_t", "system_id"), ("uint8_t", "component_id")))
#: ours: per axis the PID gain params (what SMESC wrote; the loops take them at the next
#: step), SMESC's last window cost J (eq. 15), its target
#: e^g (eq. 18) and sliding variable S = ln J − g (eq. 17), NaN before the axis's first
#: update; updates per axis, whether a session adapts, the bit mask of its axes (SMESC_AXES)
SMESC_STATUS = Topic("smesc_status", (
    _STAMP, ("float[4]", "kp"), ("float[4]", "ki"), ("float[4]", "kd"), ("float[4]", "cost_j"),
    ("float[4]", "target_g"), ("float[4]", "sliding_s"), ("uint16_t[4]", "updates"),
    ("uint8_t", "active"), ("uint8_t", "axes")))

#: every topic, in subscription (msg_id) order
TOPICS = (VEHICLE_ATTITUDE, VEHICLE_ATTITUDE_SETPOINT, VEHICLE_ANGULAR_VELOCITY,
          VEHICLE_RATES_SETPOINT, ACTUATOR_OUTPUTS, ACTUATOR_MOTORS, VEHICLE_LOCAL_POSITION,
          VEHICLE_LOCAL_POSITION_SETPOINT, VEHICLE_GLOBAL_POSITION, BATTERY_STATUS,
          VEHICLE_STATUS, SMESC_STATUS)

# PX4's vehicle_status values
ARMING_STATE_DISARMED, ARMING_STATE_ARMED = 1, 2
VEHICLE_TYPE_ROTARY_WING = 1
MAV_TYPE_QUADROTOR = 2
#: nav_state by PX4 custom main mode, sub mode (PX4's px4_custom_mode.h ↔ VehicleStatus
#: NAVIGATION_STATE_*); AUTO and POSCTL by sub mode
NAV_STATE_BY_MAIN_MODE = {1: 0, 2: 1, 3: 2, 5: 10, 6: 14, 7: 15, 10: 13}
NAV_STATE_BY_SUB_MODE = {(4, 2): 17, (4, 3): 4, (4, 4): 3, (4, 5): 5, (4, 6): 18, (4, 8): 19,
                         (4, 9): 20, (4, 10): 22, (3, 1): 21, (3, 2): 6}
NAV_STATE_AUTO_LOITER = 4


def nav_state(custom_mode: int) -> int:
    """PX4's ``nav_state`` for a HEARTBEAT ``custom_mode`` (main << 16 | sub << 24); a mode
    PX4 has no state for reads as AUTO.LOITER (hold)."""
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    state = NAV_STATE_BY_SUB_MODE.get((main, sub))
    if state is not None:
        return state
    if main == 4:
        return NAV_STATE_AUTO_LOITER
    return NAV_STATE_BY_MAIN_MODE.get(main, NAV_STATE_AUTO_LOITER)
