"""The remaining GCS-link messages of docs/protocol.md, each through the real processes."""

from __future__ import annotations

import math
import os
import time

from pymavlink import mavutil

from autopilot.testing.live_vehicle import GROUND_PACE, LiveVehicle
from simlink.contract.frames import euler_to_quaternion, quaternion_to_euler
from simlink.contract.geodesy import Home

MAV = mavutil.mavlink


def test_position_status_and_quaternion_streams(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v")
    home = Home()
    status = vehicle.recv("SYS_STATUS", 5)
    assert status is not None
    assert status.onboard_control_sensors_health & MAV.MAV_SYS_STATUS_SENSOR_3D_GYRO
    assert status.onboard_control_sensors_health & MAV.MAV_SYS_STATUS_PREARM_CHECK  # armable
    home_msg = vehicle.recv("HOME_POSITION", 5)
    assert home_msg is not None
    assert abs(home_msg.latitude * 1e-7 - home.latitude_deg) < 1e-6
    assert abs(home_msg.longitude * 1e-7 - home.longitude_deg) < 1e-6
    assert abs(home_msg.altitude * 1e-3 - home.altitude_amsl_m) < 1e-3
    gpi = vehicle.recv("GLOBAL_POSITION_INT", 5)
    # on the ground at home: AMSL = home altitude, relative altitude 0 (noise: 1 cm)
    assert abs(gpi.lat * 1e-7 - home.latitude_deg) < 1e-5
    assert abs(gpi.alt * 1e-3 - home.altitude_amsl_m) < 0.05
    assert abs(gpi.relative_alt) < 50
    quat = vehicle.recv("ATTITUDE_QUATERNION", 5)
    norm = math.sqrt(quat.q1 ** 2 + quat.q2 ** 2 + quat.q3 ** 2 + quat.q4 ** 2)
    assert abs(norm - 1.0) < 1e-5
    assert all(abs(a) < math.radians(1.0) for a in quaternion_to_euler(quat.q1, quat.q2, quat.q3,
                                                                       quat.q4)[:2])
    ext = vehicle.recv("EXTENDED_SYS_STATE", 5)
    assert ext is not None and ext.landed_state == MAV.MAV_LANDED_STATE_ON_GROUND


def test_attitude_target_with_thrust_flies_open_loop_thrust(procs, tmp_path):
    """SET_ATTITUDE_TARGET with a thrust (no altitude hold): a thrust above hover climbs."""
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=2.0)
    assert vehicle.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == MAV.MAV_RESULT_ACCEPTED
    assert vehicle.command(MAV.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7)).result == MAV.MAV_RESULT_ACCEPTED
    assert vehicle.wait_altitude(2.5, 0.2, 20) is not None
    q = euler_to_quaternion(0.0, 0.0, 0.0)

    def target(thrust):
        vehicle.gcs.mav.set_attitude_target_send(0, 1, 1, 0b0000_0111, q, 0, 0, 0, thrust)

    for _ in range(5):
        target(0.6)             # hover is 0.5 at thrust-to-weight 2
    ack = vehicle.command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    climbed = None
    for _ in range(200):
        target(0.6)
        msg = vehicle.recv("LOCAL_POSITION_NED", 0.05)
        if msg is not None and -msg.z > 4.0:
            climbed = msg
            break
    assert climbed is not None and climbed.vz < -0.5        # climbing (NED: vz < 0)
    tgt = vehicle.recv("ATTITUDE_TARGET", 3)
    assert tgt is not None and abs(tgt.thrust - 0.6) < 0.01
    # back to a safe hold: stop streaming -> offboard loss failsafe -> hold
    assert vehicle.recv("STATUSTEXT", 10, lambda m: "offboard lost" in m.text) is not None


def test_setup_signing_rotates_the_key_only_over_an_authenticated_link(procs, tmp_path):
    key_file = tmp_path / "key"
    old_key, new_key = os.urandom(32), os.urandom(32)
    key_file.write_bytes(old_key)
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=GROUND_PACE,
                          extra_ap_args=["--signing-key", str(key_file)])
    # unsigned SETUP_SIGNING (an attacker on the network): refused, key file untouched
    vehicle.gcs.mav.setup_signing_send(1, 1, list(new_key), 1)
    assert vehicle.recv("STATUSTEXT", 5, lambda m: "SETUP_SIGNING refused" in m.text
                        or m.text.startswith("Signing: dropped")) is not None
    assert key_file.read_bytes() == old_key
    # signed with the current key: the new key is installed and saved
    vehicle.gcs.setup_signing(old_key, sign_outgoing=True, link_id=7)
    vehicle.gcs.mav.setup_signing_send(1, 1, list(new_key), 1)
    # (the confirmation STATUSTEXT is already signed with the new key, which this GCS, still
    # on the old one, drops: watch the key file instead)
    deadline = time.monotonic() + 5.0
    while key_file.read_bytes() != new_key and time.monotonic() < deadline:
        time.sleep(0.05)
    assert key_file.read_bytes() == new_key
    # the old key no longer commands the vehicle; the new one does
    assert vehicle.command(MAV.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1, timeout_s=1.5) is None
    vehicle.gcs.setup_signing(new_key, sign_outgoing=True, link_id=8)
    ack = vehicle.command(MAV.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    assert ack is not None and ack.result == MAV.MAV_RESULT_ACCEPTED


def test_a_first_key_by_setup_signing_only_on_the_ground(procs, tmp_path):
    """No key configured: SETUP_SIGNING installs the first one while disarmed (the bench setup
    ArduPilot allows over USB), and is refused in flight."""
    key = os.urandom(32)
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=3.0)
    assert vehicle.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == MAV.MAV_RESULT_ACCEPTED
    vehicle.gcs.mav.setup_signing_send(1, 1, list(key), 1)
    assert vehicle.recv("STATUSTEXT", 5, lambda m: "SETUP_SIGNING refused: armed" in m.text)
    assert vehicle.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == MAV.MAV_RESULT_ACCEPTED
    vehicle.gcs.mav.setup_signing_send(1, 1, list(key), 1)
    # (the confirmation is signed with the new key; this GCS, with none, still reads it)
    confirmed = vehicle.recv("STATUSTEXT", 5, lambda m: m.text.startswith("Signing key updated"))
    assert confirmed is not None
    # from now on an unsigned command is dropped, a signed one obeyed
    assert vehicle.command(MAV.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1, timeout_s=1.5) is None
    vehicle.gcs.setup_signing(key, sign_outgoing=True, link_id=3)
    ack = vehicle.command(MAV.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    assert ack is not None and ack.result == MAV.MAV_RESULT_ACCEPTED


def test_quad_sitl_signs_its_vehicle(procs, tmp_path):
    """quad-sitl --signing-key: the flight runs with the vehicle's links signed; a bad key file
    is refused before anything starts."""
    bad = tmp_path / "bad.key"
    bad.write_text("not a key")
    rc, _, stderr = procs.run_sitl(["--tuner", "fixed", "--duration", "0.5", "--signing-key",
                                    str(bad)], tmp_path / "bad")
    assert rc == 1 and "signing key" in stderr
    good = tmp_path / "good.key"
    good.write_text(os.urandom(32).hex())
    rc, _, stderr = procs.run_sitl(["--tuner", "fixed", "--duration", "0.5", "--signing-key",
                                    str(good)], tmp_path / "good")
    assert rc == 0, stderr
    # every frame the vehicle sent its ground stations is signed (the tlog's records: an
    # 8-byte time, then the frame as sent; MAVLink 2 incompat flag 1 = signed, 13 more bytes)
    data = (tmp_path / "good" / "flight.tlog").read_bytes()
    flags, offset = [], 0
    while offset < len(data):
        frame = data[offset + 8:]
        assert frame[0] == 0xFD
        flags.append(frame[2])
        offset += 8 + 12 + frame[1] + (13 if frame[2] & 1 else 0)
    assert flags and all(f & mavutil.mavlink.MAVLINK_IFLAG_SIGNED for f in flags)
