"""MAVLink 2 signing on the GCS link: only correctly signed, fresh messages are obeyed."""

from __future__ import annotations

import json
import os
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink
from pymavlink.generator.mavcrc import x25crc

from autopilot.testing.live_vehicle import GROUND_PACE, LiveVehicle

MAV = mavutil.mavlink


@pytest.fixture
def key_file(tmp_path):
    path = tmp_path / "signing.key"
    path.write_text(os.urandom(32).hex() + "\n")
    return path


def signed_packer(key: bytes) -> mavlink.MAVLink:
    """A MAVLink instance that signs what it packs (timestamp from now, 10 us units since 2015)."""
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = 3
    mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)
    return mav


def roll_kp(vehicle, signer: mavlink.MAVLink) -> float:
    """Read the value in effect (the request must be signed too)."""
    vehicle.gcs.write(signer.param_request_read_encode(1, 1, b"ATT_ROLL_KP", -1).pack(signer))
    return vehicle.recv("PARAM_VALUE", 3, lambda m: m.param_id == "ATT_ROLL_KP").param_value


def tampered(frame: bytes) -> bytes:
    """Change the param value byte but keep a valid CRC: only the signature can tell."""
    data = bytearray(frame)
    payload_len = data[1]
    data[10] ^= 0x01                                   # first payload byte (param_value)
    crc = x25crc(bytes(data[1:10 + payload_len]))
    crc.accumulate(bytes([mavlink.MAVLink_param_set_message.crc_extra]))
    data[10 + payload_len:12 + payload_len] = crc.crc.to_bytes(2, "little")
    return bytes(data)


def test_only_correctly_signed_fresh_messages_are_accepted(procs, tmp_path, key_file):
    key = bytes.fromhex(key_file.read_text())
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=GROUND_PACE,
                          extra_ap_args=["--signing-key", str(key_file)])
    right = signed_packer(key)
    vehicle.gcs.mav.param_request_read_send(1, 1, b"ATT_ROLL_KP", -1)     # unsigned: ignored
    assert vehicle.recv("PARAM_VALUE", 1.0) is None
    baseline = roll_kp(vehicle, right)
    assert baseline == pytest.approx(1.0)

    # 1. unsigned PARAM_SET and arm: dropped (the unsigned GCS still sees the vehicle)
    vehicle.param_set("ATT_ROLL_KP", 0.4)
    vehicle.gcs.mav.command_long_send(1, 1, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    assert vehicle.recv("COMMAND_ACK", 1.0) is None
    # 2. wrong key, on the same stream as the genuine GCS and far in the future: with
    #    pymavlink's stock check this would poison the stream's timestamp and lock the
    #    genuine GCS out; the vehicle checks the hash first
    wrong = signed_packer(os.urandom(32))
    wrong.signing.timestamp += 10**12
    vehicle.gcs.write(wrong.param_set_encode(1, 1, b"ATT_ROLL_KP", 0.41, 9).pack(wrong))
    # 3. tampered: right key, payload changed after signing (CRC fixed up)
    vehicle.gcs.write(tampered(right.param_set_encode(1, 1, b"ATT_ROLL_KP", 0.42, 9).pack(right)))
    assert roll_kp(vehicle, right) == pytest.approx(baseline)

    # 4. correctly signed: accepted
    good = right.param_set_encode(1, 1, b"ATT_ROLL_KP", 0.43, 9).pack(right)
    vehicle.gcs.write(good)
    assert vehicle.recv("PARAM_VALUE", 3, lambda m: m.param_id == "ATT_ROLL_KP"
                        and abs(m.param_value - 0.43) < 1e-6) is not None
    restore = right.param_set_encode(1, 1, b"ATT_ROLL_KP", 1.0, 9).pack(right)
    vehicle.gcs.write(restore)
    assert vehicle.recv("PARAM_VALUE", 3, lambda m: m.param_id == "ATT_ROLL_KP"
                        and abs(m.param_value - 1.0) < 1e-6) is not None
    # 5. replay of the accepted 0.43 frame: dropped
    vehicle.gcs.write(good)
    assert roll_kp(vehicle, right) == pytest.approx(1.0)

    # a client with the key (pymavlink's own signing) can command the vehicle
    vehicle.gcs.setup_signing(key, sign_outgoing=True, link_id=5)
    ack = vehicle.command(MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack is not None and ack.result == MAV.MAV_RESULT_ACCEPTED
    text = vehicle.recv("STATUSTEXT", 8, lambda m: m.text.startswith("Signing: dropped"))
    assert text is not None

    vehicle.stop_autopilot()
    counters = json.loads((vehicle.workdir / "autopilot_result.json").read_text())["signing"]
    # unsigned: PARAM_REQUEST_READ, PARAM_SET, COMMAND_LONG (heartbeats are exempt)
    assert counters["unsigned_rejected"] >= 3
    assert counters["bad_signature"] >= 2          # wrong key, tampered
    assert counters["replayed"] >= 1
    assert counters["accepted"] >= 3


def test_bad_key_file_is_refused_with_a_clear_error(procs, tmp_path):
    import subprocess
    import sys
    bad = tmp_path / "short.key"
    bad.write_bytes(b"\x01" * 10)
    out = subprocess.run([sys.executable, "-m", "autopilot.main", "--signing-key", str(bad),
                          "--gcs-port", "0", "--api-port", "0", "--sim-port", "9"],
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == 2
    assert "32 raw bytes or 64 hex characters" in out.stderr
