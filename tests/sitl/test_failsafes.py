"""Failsafes fire in simulated time (docs/protocol.md): offboard set-point loss and GCS link loss."""

from __future__ import annotations

import math
import struct
import time

from pymavlink import mavutil

from autopilot.testing.live_vehicle import LiveVehicle

MAV = mavutil.mavlink


def int_param(value: int) -> float:
    return struct.unpack("<f", struct.pack("<i", value))[0]


def airborne(vehicle: LiveVehicle) -> None:
    vehicle.take_off(timeout_s=20)


def enter_offboard(vehicle: LiveVehicle, mask: int, position_ned_m) -> None:
    """Stream a SET_POSITION_TARGET_LOCAL_NED, switch to OFFBOARD, and keep streaming until a
    HEARTBEAT shows it (main mode 6); the stream then stops, as a lost offboard link does."""
    def target():
        vehicle.gcs.mav.set_position_target_local_ned_send(0, 1, 1, MAV.MAV_FRAME_LOCAL_NED,
                                                           mask, *position_ned_m, 0, 0, 0, 0, 0,
                                                           0, 0, 0)
    target()
    ack = vehicle.command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    assert any(target() or vehicle.recv("HEARTBEAT", 0.05,
                                        lambda m: (m.custom_mode >> 16) & 0xFF == 6)
               for _ in range(100)), "not in offboard"


def test_offboard_loss_holds_then_lands(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=4.0)
    vehicle.param_set("COM_FS_HOLD_T", 1.0)
    assert vehicle.recv("PARAM_VALUE", 3, lambda m: m.param_id == "COM_FS_HOLD_T") is not None
    airborne(vehicle)
    # offboard needs set-points before the switch (as PX4): stream a position target
    enter_offboard(vehicle, 0b0000_1111_1111_1000, (1.0, 0.0, -3.0))   # position, yaw ignored
    # stop streaming: after COM_OF_LOSS_T (1 s simulated) the failsafe holds, then lands
    text = vehicle.recv("STATUSTEXT", 10, lambda m: "offboard lost" in m.text)
    assert text is not None and text.severity == MAV.MAV_SEVERITY_CRITICAL
    assert vehicle.recv("STATUSTEXT", 10, lambda m: "landing" in m.text) is not None
    hb = vehicle.recv("HEARTBEAT", 5, lambda m: (m.custom_mode >> 24) & 0xFF == 6)  # AUTO.LAND
    assert hb is not None
    assert vehicle.recv("HEARTBEAT", 40,
                        lambda m: not m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED) is not None


def test_gcs_link_loss_triggers_nav_dll_act(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=4.0)
    vehicle.param_set("COM_DL_LOSS_T", 2.0)
    vehicle.param_set("NAV_DLL_ACT", int_param(3), MAV.MAV_PARAM_TYPE_INT32)   # land
    assert vehicle.recv("PARAM_VALUE", 3, lambda m: m.param_id == "NAV_DLL_ACT") is not None
    airborne(vehicle)
    # the GCS goes silent (no more HEARTBEATs): 2 s of simulated time later, the vehicle lands
    text = vehicle.recv("STATUSTEXT", 10, lambda m: "gcs link lost" in m.text, heartbeat=False)
    assert text is not None and "landing" in text.text
    hb = vehicle.recv("HEARTBEAT", 5, lambda m: (m.custom_mode >> 24) & 0xFF == 6, heartbeat=False)
    assert hb is not None


def test_manual_disarm_after_a_failsafe_landing_clears_it_for_the_next_flight(procs, tmp_path):
    """Issue 13, unsafe bug 2: offboard loss → hold → land; the user disarms on touchdown before
    COM_DISARM_LAND; the next flight (arm, take off, hold, land) sees no failsafe at all."""
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=4.0)
    for name, value in (("COM_FS_HOLD_T", 1.0), ("COM_DISARM_LAND", 15.0)):
        vehicle.param_set(name, value)
        assert vehicle.recv("PARAM_VALUE", 3, lambda m, n=name: m.param_id == n) is not None
    airborne(vehicle)
    enter_offboard(vehicle, 0b0000_1101_1111_1000, (0.0, 0.0, -2.5))   # position and yaw
    # the set-points stop: hold, then land
    assert vehicle.recv("STATUSTEXT", 10, lambda m: "offboard lost for too long" in m.text)
    assert vehicle.recv("STATUSTEXT", 30, lambda m: m.text == "Landing detected") is not None
    # the user disarms on touchdown, long before COM_DISARM_LAND (15 s) would
    ack = vehicle.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    hb = vehicle.recv("HEARTBEAT", 5, lambda m: not m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb is not None
    # disarmed, the vehicle waits in AUTO.LOITER, not in the failsafe's AUTO.LAND, and healthy
    hb = vehicle.recv("HEARTBEAT", 5, lambda m: not m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED
                      and (m.custom_mode >> 16) & 0xFF == 4)
    assert hb is not None and (hb.custom_mode >> 24) & 0xFF == 3, hex(hb.custom_mode)
    assert hb.system_status == MAV.MAV_STATE_STANDBY
    # the next flight: arm (in hold), take off, hold for longer than COM_FS_HOLD_T, land
    texts = []
    def record(kind, timeout_s, condition=None):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = vehicle.recv([kind, "STATUSTEXT"], deadline - time.monotonic())
            if msg is None:
                return None
            if msg.get_type() == "STATUSTEXT":
                texts.append(msg.text)
            if msg.get_type() == kind and (condition is None or condition(msg)):
                return msg
        return None
    vehicle.gcs.mav.command_long_send(1, 1, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    assert record("COMMAND_ACK", 5).result == MAV.MAV_RESULT_ACCEPTED
    vehicle.gcs.mav.command_long_send(1, 1, MAV.MAV_CMD_NAV_TAKEOFF, 0, *([math.nan] * 7))
    assert record("COMMAND_ACK", 5).result == MAV.MAV_RESULT_ACCEPTED
    assert record("STATUSTEXT", 30, lambda m: m.text.startswith("Takeoff complete")) is not None
    start = record("LOCAL_POSITION_NED", 5)
    assert record("LOCAL_POSITION_NED", 30,
                  lambda m: m.time_boot_ms - start.time_boot_ms > 5000) is not None
    vehicle.gcs.mav.command_long_send(1, 1, MAV.MAV_CMD_NAV_LAND, 0, *([0.0] * 7))
    assert record("COMMAND_ACK", 5).result == MAV.MAV_RESULT_ACCEPTED
    assert record("STATUSTEXT", 30, lambda m: m.text == "Landing detected") is not None
    assert "Armed (hold)" in texts
    assert not [t for t in texts if "ailsafe" in t], texts
