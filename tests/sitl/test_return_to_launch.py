"""Return to launch as PX4's (issue 13, point 5): AUTO.RTL and MAV_CMD_NAV_RETURN_TO_LAUNCH,
RTL_RETURN_ALT / RTL_DESCEND_ALT, and Return as a failsafe action, through real processes."""

from __future__ import annotations

import math
import struct

from pymavlink import mavutil
from test_gcs_services import command_int, global_of

from autopilot.testing.live_vehicle import LiveVehicle

MAV = mavutil.mavlink
RTL_CUSTOM_MODE = (4 << 16) | (5 << 24)


def set_params(vehicle: LiveVehicle, **values) -> None:
    for name, value in values.items():
        if isinstance(value, int):
            vehicle.param_set(name, struct.unpack("<f", struct.pack("<i", value))[0],
                              MAV.MAV_PARAM_TYPE_INT32)
        else:
            vehicle.param_set(name, value)
        assert vehicle.recv("PARAM_VALUE", 3, lambda m, n=name: m.param_id == n) is not None


def test_auto_rtl_climbs_returns_descends_and_lands_at_home(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=4.0)
    set_params(vehicle, RTL_RETURN_ALT=5.0, RTL_DESCEND_ALT=3.0, MPC_XY_CRUISE=4.0)
    vehicle.take_off()
    lat, lon = global_of(10.0, 6.0)
    ack = command_int(vehicle, MAV.MAV_CMD_DO_REPOSITION, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                      params=(-1, 1, 0, math.nan), x=lat, y=lon, z=2.5)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    assert vehicle.recv("LOCAL_POSITION_NED", 40, lambda m: math.hypot(m.x - 10, m.y - 6) < 0.5
                        and math.hypot(m.vx, m.vy) < 0.2) is not None
    # the mode, by DO_SET_MODE (what QGC's "Return" sends): AUTO.RTL in the HEARTBEAT
    ack = vehicle.command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 5)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    assert vehicle.recv("HEARTBEAT", 3, lambda m: m.custom_mode == RTL_CUSTOM_MODE) is not None
    samples = []
    landed = None
    for _ in range(3000):
        msg = vehicle.recv(["LOCAL_POSITION_NED", "HEARTBEAT"], 1.0)
        if msg is None:
            continue
        if msg.get_type() == "HEARTBEAT":
            if not msg.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED:
                landed = msg
                break
            continue
        samples.append(msg)
    assert landed is not None, "never disarmed after the return"
    # climbed where it was to RTL_RETURN_ALT before leaving, flew home at it, came down there
    far = [m for m in samples if math.hypot(m.x, m.y) > 8.0]
    assert max(-m.z for m in far) > 4.7
    top = next(i for i, m in enumerate(samples) if -m.z > 4.7)
    assert all(math.hypot(m.x - 10, m.y - 6) < 0.5 for m in samples[:top])     # straight up
    cruise = [m for m in samples if 2.0 < math.hypot(m.x, m.y) < 8.0]
    assert cruise and all(abs(-m.z - 5.0) < 0.5 for m in cruise)
    assert any(abs(-m.z - 3.0) < 0.3 and math.hypot(m.x, m.y) < 0.5 for m in samples)
    end = samples[-1]
    assert math.hypot(end.x, end.y) < 0.5 and -end.z < 0.1
    # and the disarmed vehicle waits in hold, not in a return the next arming would resume
    hb = vehicle.recv("HEARTBEAT", 3)
    assert hb.custom_mode == (4 << 16) | (3 << 24)


def test_gcs_link_loss_returns_with_nav_dll_act_2(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=4.0)
    # (no return cone: from home it would not climb at all, as PX4)
    set_params(vehicle, COM_DL_LOSS_T=2.0, NAV_DLL_ACT=2, RTL_RETURN_ALT=4.0, RTL_CONE_ANG=0)
    vehicle.take_off()
    text = vehicle.recv("STATUSTEXT", 10, lambda m: "gcs link lost" in m.text, heartbeat=False)
    assert text is not None and "returning" in text.text
    hb = vehicle.recv("HEARTBEAT", 5, lambda m: m.custom_mode == RTL_CUSTOM_MODE, heartbeat=False)
    assert hb is not None
    assert vehicle.recv("LOCAL_POSITION_NED", 20, lambda m: -m.z > 3.8, heartbeat=False)
    # the command itself, once the link is back: MAV_CMD_NAV_RETURN_TO_LAUNCH is accepted
    assert vehicle.command(MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == MAV.MAV_RESULT_ACCEPTED
