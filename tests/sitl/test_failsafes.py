"""Failsafes fire in simulated time (SPEC §12): offboard set-point loss and GCS link loss."""

from __future__ import annotations

import math
import struct

from pymavlink import mavutil

from gcs_vehicle import Vehicle

MAV = mavutil.mavlink


def int_param(value: int) -> float:
    return struct.unpack("<f", struct.pack("<i", value))[0]


def airborne(vehicle: Vehicle) -> None:
    assert vehicle.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == MAV.MAV_RESULT_ACCEPTED
    assert vehicle.command(MAV.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7)).result == MAV.MAV_RESULT_ACCEPTED
    assert vehicle.wait_altitude(2.5, 0.2, 20) is not None


def test_offboard_loss_holds_then_lands(procs, tmp_path):
    vehicle = Vehicle(procs, tmp_path / "v", speed_factor=4.0)
    vehicle.param_set("COM_FS_HOLD_T", 1.0)
    assert vehicle.recv("PARAM_VALUE", 3, lambda m: m.param_id == "COM_FS_HOLD_T") is not None
    airborne(vehicle)
    # offboard needs set-points before the switch (as PX4): stream a position target
    mask = 0b0000_1111_1111_1000          # position only (x, y, z used), yaw ignored
    def target():
        vehicle.gcs.mav.set_position_target_local_ned_send(0, 1, 1, MAV.MAV_FRAME_LOCAL_NED,
                                                           mask, 1.0, 0.0, -3.0, 0, 0, 0, 0, 0,
                                                           0, 0, 0)
    target()
    ack = vehicle.command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    # keep streaming until a HEARTBEAT shows OFFBOARD (main mode 6)
    in_offboard = False
    for _ in range(100):
        target()
        if vehicle.recv("HEARTBEAT", 0.05, lambda m: (m.custom_mode >> 16) & 0xFF == 6):
            in_offboard = True
            break
    assert in_offboard, "not in offboard"
    # stop streaming: after COM_OF_LOSS_T (1 s simulated) the failsafe holds, then lands
    text = vehicle.recv("STATUSTEXT", 10, lambda m: "offboard lost" in m.text)
    assert text is not None and text.severity == MAV.MAV_SEVERITY_CRITICAL
    assert vehicle.recv("STATUSTEXT", 10, lambda m: "landing" in m.text) is not None
    hb = vehicle.recv("HEARTBEAT", 5, lambda m: (m.custom_mode >> 24) & 0xFF == 6)  # AUTO.LAND
    assert hb is not None
    assert vehicle.recv("HEARTBEAT", 40,
                        lambda m: not m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED) is not None


def test_gcs_link_loss_triggers_nav_dll_act(procs, tmp_path):
    vehicle = Vehicle(procs, tmp_path / "v", speed_factor=4.0)
    vehicle.param_set("COM_DL_LOSS_T", 2.0)
    vehicle.param_set("NAV_DLL_ACT", int_param(3), MAV.MAV_PARAM_TYPE_INT32)   # land
    assert vehicle.recv("PARAM_VALUE", 3, lambda m: m.param_id == "NAV_DLL_ACT") is not None
    airborne(vehicle)
    # the GCS goes silent (no more HEARTBEATs): 2 s of simulated time later, the vehicle lands
    text = vehicle.recv("STATUSTEXT", 10, lambda m: "gcs link lost" in m.text, heartbeat=False)
    assert text is not None and "landing" in text.text
    hb = vehicle.recv("HEARTBEAT", 5, lambda m: (m.custom_mode >> 24) & 0xFF == 6, heartbeat=False)
    assert hb is not None
