"""``quad-gcs`` against the real processes: params, QGC files, commands, telemetry, signing.

Every call runs the installed console script as a subprocess with
``--connect udpout:127.0.0.1:<gcs_port>``, as a user would; the harness' own pymavlink link
(``LiveVehicle.gcs``) checks what the vehicle really did.
"""

from __future__ import annotations

import math
import os
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot.sitl.supervisor import Supervisor
from autopilot.testing.live_vehicle import LiveVehicle
from params.qgc_file import import_qgc
from params.schema import ParamSchema
from params.store import ParamStore

MAV = mavlink
SCHEMA = ParamSchema.load()
N_PARAMS = len(SCHEMA)
_SCRIPT = Path(sys.executable).with_name("quad-gcs")
QUAD_GCS = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "autopilot.gcs.cli"]


def gcs(port: int, *args: str, timeout_s: float = 1.0, wall_s: float = 30.0):
    """Run quad-gcs to completion; returns the CompletedProcess (text)."""
    argv = [*QUAD_GCS, "--connect", f"udpout:127.0.0.1:{port}", "--timeout", str(timeout_s), *args]
    return subprocess.run(argv, capture_output=True, text=True, timeout=wall_s,
                          start_new_session=True)


def one_line_error(proc) -> str:
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("quad-gcs: ")
    return lines[0]


@pytest.fixture(scope="module")
def module_procs():
    registry = Supervisor()
    try:
        yield registry
    finally:
        registry.cleanup()


@pytest.fixture(scope="module")
def vehicle(module_procs, tmp_path_factory):
    """One ground-idle vehicle shared by the param tests (each test uses its own params)."""
    return LiveVehicle(module_procs, tmp_path_factory.mktemp("gcs") / "vehicle", speed_factor=1.0)


def drain(vehicle: LiveVehicle, limit_s: float = 1.0) -> None:
    """Read what queued up on the harness link while a quad-gcs process ran: with the sim
    running faster than real time the telemetry fills the socket buffer in well under a
    second, and a full buffer drops the next answer."""
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline and vehicle.gcs.recv_msg() is not None:
        pass


def harness_value(vehicle: LiveVehicle, name: str) -> float:
    """param_value as the harness reads it (raw float field)."""
    drain(vehicle)
    return vehicle.param_value(name, timeout_s=1.0)


def get(vehicle: LiveVehicle, name: str) -> str:
    proc = gcs(vehicle.gcs_port, "param", "get", name)
    assert proc.returncode == 0, proc.stderr
    out_name, value = proc.stdout.split()
    assert out_name == name
    return value


# -- params ---------------------------------------------------------------------------------

def test_param_list_shows_every_param(vehicle):
    proc = gcs(vehicle.gcs_port, "param", "list")
    assert proc.returncode == 0, proc.stderr
    rows = [line.split() for line in proc.stdout.splitlines()]
    assert [r[0] for r in rows] == [d.name for d in SCHEMA]          # all of them, by index
    values = dict(rows)
    assert float(values["ALT_KP"]) == SCHEMA["ALT_KP"].default
    assert values["NAV_DLL_ACT"] == str(SCHEMA["NAV_DLL_ACT"].default)  # INT32 decoded bytewise
    assert values["ATT_ROLL_KD"] == "0.15"                            # shortest float32 text


def test_param_get_set_and_survives_restart(vehicle):
    assert get(vehicle, "ATT_ROLL_KP") == "1.0"
    proc = gcs(vehicle.gcs_port, "param", "set", "ATT_ROLL_KP", "0.31")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["ATT_ROLL_KP", "0.31"]             # the vehicle's echo
    assert get(vehicle, "ATT_ROLL_KP") == "0.31"
    # an INT32 param, bytewise on the wire
    proc = gcs(vehicle.gcs_port, "param", "set", "COM_OBL_ACT", "2")
    assert proc.returncode == 0, proc.stderr
    assert get(vehicle, "COM_OBL_ACT") == "2"
    vehicle.stop_autopilot()
    vehicle.start_autopilot()
    assert get(vehicle, "ATT_ROLL_KP") == "0.31"
    assert get(vehicle, "COM_OBL_ACT") == "2"
    assert harness_value(vehicle, "ATT_ROLL_KP") == pytest.approx(0.31, abs=1e-7)


@pytest.mark.parametrize("name, value, reason", [
    ("NO_SUCH_PARAM", "1.0", "no parameter NO_SUCH_PARAM on the vehicle (DOES_NOT_EXIST)"),
    ("ALT_KI", "nan", "ALT_KI = nan rejected: VALUE_OUT_OF_RANGE (value in effect: 1.5)"),
    ("ALT_KI", "1e6", "ALT_KI = 1000000.0 rejected: VALUE_OUT_OF_RANGE (value in effect: 1.5)"),
    ("ALT_KI", "-1", "ALT_KI = -1.0 rejected: VALUE_OUT_OF_RANGE (value in effect: 1.5)"),
    ("NAV_DLL_ACT", "4", "NAV_DLL_ACT = 4 rejected: VALUE_OUT_OF_RANGE (value in effect: 1)"),
    ("SYS_PARAM_VER", "2", "SYS_PARAM_VER = 2 rejected: READ_ONLY (value in effect: 1)"),
])
def test_param_set_rejected_exits_1_and_changes_nothing(vehicle, name, value, reason):
    before = None if name == "NO_SUCH_PARAM" else struct.pack("<f", harness_value(vehicle, name))
    proc = gcs(vehicle.gcs_port, "param", "set", name, value)
    assert proc.returncode == 1, (proc.stdout, proc.stderr)
    assert one_line_error(proc) == f"quad-gcs: {reason}"
    assert proc.stdout == ""
    if before is not None:
        assert struct.pack("<f", harness_value(vehicle, name)) == before


@pytest.mark.parametrize("args, message", [
    (("param", "set", "ALT_KI", "abc"), "ALT_KI is a float parameter; 'abc' is not a number"),
    (("param", "set", "NAV_DLL_ACT", "1.5"), "NAV_DLL_ACT is an integer parameter; 1.5 is not an integer"),
    (("param", "get", "A_NAME_LONGER_THAN_16"), "must be 1 to 16 characters"),
    (("param", "load", "/nonexistent/x.params"), "no such file"),
])
def test_bad_input_exits_2(vehicle, args, message):
    proc = gcs(vehicle.gcs_port, *args)
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert message in one_line_error(proc)


def test_param_save_modify_load_round_trip(vehicle, tmp_path):
    saved = tmp_path / "vehicle.params"
    proc = gcs(vehicle.gcs_port, "param", "save", str(saved))
    assert proc.returncode == 0, proc.stderr
    text = saved.read_text()
    # QGroundControl's format: the header, then Vehicle-Id Component-Id Name Value Type
    assert text.startswith("# Onboard parameters for Vehicle 1\n")
    assert "# Vehicle-Id Component-Id Name Value Type\n" in text
    rows = [line.split("\t") for line in text.splitlines() if not line.startswith("#")]
    assert len(rows) == N_PARAMS and all(len(r) == 5 and r[:2] == ["1", "1"] for r in rows)
    store = ParamStore(SCHEMA)
    import_qgc(store, saved)              # the vehicle's own strict reader accepts it
    assert store.get("ALT_KD") == SCHEMA["ALT_KD"].default
    # edit two values as a user would, then load the file back through the process
    edited = tmp_path / "edited.params"
    lines = []
    for line in text.splitlines():
        fields = line.split("\t")
        if len(fields) == 5 and fields[2] == "ATT_PITCH_KP":
            fields[3] = "0.27"
        if len(fields) == 5 and fields[2] == "MIS_TAKEOFF_ALT":
            fields[3] = "3.5"
        lines.append("\t".join(fields))
    edited.write_text("\n".join(lines) + "\n")
    proc = gcs(vehicle.gcs_port, "param", "load", str(edited))
    assert proc.returncode == 0, proc.stderr
    assert "ATT_PITCH_KP 1.0 -> 0.27" in proc.stdout
    assert "MIS_TAKEOFF_ALT 2.5 -> 3.5" in proc.stdout
    assert f"2 changed, {N_PARAMS - 2} unchanged, 0 failed" in proc.stdout
    assert get(vehicle, "ATT_PITCH_KP") == "0.27"
    persisted = ParamStore(SCHEMA)
    import_qgc(persisted, vehicle.param_file)   # and the vehicle persisted both
    assert persisted.get("MIS_TAKEOFF_ALT") == 3.5
    # a file with one refused value and one unknown name: each failure reported, the rest loads
    partial = tmp_path / "partial.params"
    partial.write_text("# hand-written\n1\t1\tALT_KD\t5.0\t9\n1\t1\tALT_KI\t99.0\t9\n"
                       "1\t1\tNOT_A_PARAM\t1\t6\n")
    proc = gcs(vehicle.gcs_port, "param", "load", str(partial))
    assert proc.returncode == 1
    errors = proc.stderr.strip().splitlines()
    assert errors == ["quad-gcs: ALT_KI: ALT_KI = 99.0 rejected: VALUE_OUT_OF_RANGE (value in effect: 1.5)",
                      "quad-gcs: NOT_A_PARAM: no such parameter on the vehicle (DOES_NOT_EXIST)"]
    assert "1 changed, 0 unchanged, 2 failed" in proc.stdout
    assert get(vehicle, "ALT_KD") == "5.0" and get(vehicle, "ALT_KI") == "1.5"
    # a malformed file is bad input: nothing is sent
    broken = tmp_path / "broken.params"
    broken.write_text("1\t1\tALT_KD\t4.0\t9\n1\t1\tALT_KD\n")
    proc = gcs(vehicle.gcs_port, "param", "load", str(broken))
    assert proc.returncode == 2
    assert "line 2: expected 5 fields" in one_line_error(proc)
    assert get(vehicle, "ALT_KD") == "5.0"


def test_watch_prints_count_lines(vehicle):
    proc = gcs(vehicle.gcs_port, "watch", "--count", "3", "--interval", "0.2")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == 3
    for line in lines:
        for field in ("mode=hold", "disarmed", "roll=", "pitch=", "yaw=", "N=", "E=", "alt=",
                      "gains(P/I/D)", "roll=0.31/"):
            assert field in line, line
    # the simulated clock advances between lines
    times = [float(line.split()[0].removeprefix("t=").removesuffix("s")) for line in lines]
    assert times == sorted(times) and times[-1] > times[0]


# -- no vehicle -----------------------------------------------------------------------------

def test_mode_bogus_exits_2_without_connecting():
    proc = gcs(9, "mode", "bogus")
    assert proc.returncode == 2
    assert one_line_error(proc).startswith("quad-gcs: unknown mode 'bogus' (choose from hold, ")


def test_timeout_with_nobody_listening_exits_3_quickly():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = gcs(port, "--retries", "1", "param", "list", timeout_s=0.3)
    assert proc.returncode == 3
    error = one_line_error(proc)
    assert error.startswith(f"quad-gcs: timeout: no vehicle HEARTBEAT on "
                            f"udpout:127.0.0.1:{port} after 0.6 s. ")
    # and what to do about PX4, which answers only its first ground station
    assert "--connect udpin:" in error


# -- commands -------------------------------------------------------------------------------

@pytest.mark.heavy
def test_arm_takeoff_attitude_land(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=4.0)
    proc = gcs(vehicle.gcs_port, "takeoff", "2")
    assert proc.returncode == 1
    assert one_line_error(proc) == ("quad-gcs: MAV_CMD_NAV_TAKEOFF rejected: TEMPORARILY_REJECTED "
                                    "(Takeoff denied: not armed)")
    assert gcs(vehicle.gcs_port, "arm").returncode == 0
    assert vehicle.recv("HEARTBEAT", 3, lambda m: m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED)
    proc = gcs(vehicle.gcs_port, "takeoff", "2")
    assert proc.returncode == 0, proc.stderr
    assert "above home" in proc.stdout
    # (2 m is below MIS_TAKEOFF_ALT: it climbs to 2.5 m; wait until it holds there, so the
    # offboard flight below starts from a steady hover whatever the machine's load)
    assert vehicle.recv("LOCAL_POSITION_NED", 30, lambda m: abs(-m.z - 2.5) < 0.1
                        and abs(m.vz) < 0.1) is not None
    # offboard attitude: 4° roll at 2.5 m for 1.5 s, then back to hold
    attitude = subprocess.Popen([*QUAD_GCS, "--connect", f"udpout:127.0.0.1:{vehicle.gcs_port}",
                                 "attitude", "--roll", "4", "--pitch", "0", "--yaw", "0",
                                 "--alt", "2.5", "--duration", "1.5"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                start_new_session=True)
    procs.pids.add(attitude.pid)
    try:
        offboard = vehicle.recv("HEARTBEAT", 5, lambda m: (m.custom_mode >> 16) & 0xFF == 6)
        assert offboard is not None, "never in OFFBOARD"
        rolled = vehicle.recv("ATTITUDE", 5, lambda m: abs(math.degrees(m.roll) - 4.0) < 0.5)
        assert rolled is not None, "did not reach the commanded roll"
        # each attitude target carries the thrust of the client's altitude hold (PX4 flies an
        # ignored thrust as zero): the vehicle stays at 2.5 m, it does not fall
        fell = vehicle.recv("LOCAL_POSITION_NED", 0.8, lambda m: abs(-m.z - 2.5) > 0.4)
        assert fell is None, f"altitude {-fell.z:.2f} m during the offboard attitude"
        _out, err = attitude.communicate(timeout=15)
    finally:
        if attitude.poll() is None:
            attitude.kill()
    assert attitude.returncode == 0, err
    hold = vehicle.recv("HEARTBEAT", 3, lambda m: m.custom_mode == (4 << 16 | 3 << 24))
    assert hold is not None, "not back in hold after the attitude stream"
    proc = gcs(vehicle.gcs_port, "land")
    assert proc.returncode == 0, proc.stderr
    landed = vehicle.recv("HEARTBEAT", 30, lambda m: not m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED)
    assert landed is not None, "did not land and disarm"
    pos = vehicle.recv("LOCAL_POSITION_NED", 3)
    assert pos is not None and abs(pos.z) < 0.1
    proc = gcs(vehicle.gcs_port, "mode", "position")
    assert proc.returncode == 0 and proc.stdout.strip() == "mode position"
    assert vehicle.recv("HEARTBEAT", 3, lambda m: (m.custom_mode >> 16) & 0xFF == 3) is not None


# -- signing --------------------------------------------------------------------------------

KEY = bytes(range(32))


def test_client_signs_outgoing(tmp_path):
    """A fake vehicle reads what quad-gcs sends: every frame is MAVLink 2, signed with the key."""
    key_file = tmp_path / "key.hex"
    key_file.write_text(KEY.hex() + "\n")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.1)
    frames: list[bytes] = []
    done = threading.Event()

    def listen():
        while not done.is_set():
            try:
                frames.append(sock.recvfrom(4096)[0])
            except TimeoutError:
                pass

    thread = threading.Thread(target=listen)
    thread.start()
    try:
        proc = gcs(sock.getsockname()[1], "--signing-key", str(key_file), "--retries", "1",
                   "arm", timeout_s=0.3)
    finally:
        done.set()
        thread.join()
        sock.close()
    assert proc.returncode == 3          # nobody answered
    assert frames
    checker = mavlink.MAVLink(None)
    checker.signing.secret_key = KEY     # no allow_unsigned_callback: unsigned frames fail
    kinds = set()
    for frame in frames:
        assert frame[0] == 0xFD and frame[2] & mavlink.MAVLINK_IFLAG_SIGNED
        msg = checker.decode(bytearray(frame))      # raises on a bad signature
        assert msg.get_srcSystem() == 255 and msg.get_srcComponent() == 190
        kinds.add(msg.get_type())
    assert {"HEARTBEAT", "COMMAND_LONG"} <= kinds
    wrong = mavlink.MAVLink(None)
    wrong.signing.secret_key = bytes(32)
    with pytest.raises(mavlink.MAVError):
        wrong.decode(bytearray(frames[0]))


def test_signing_vehicle(procs, tmp_path):
    key_file = tmp_path / "key"
    key_file.write_bytes(KEY)
    os.chmod(key_file, 0o600)
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=1.0,
                      extra_ap_args=["--signing-key", str(key_file)])
    proc = gcs(vehicle.gcs_port, "--signing-key", str(key_file), "param", "set", "POS_KP", "0.1")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["POS_KP", "0.1"]
    # without the key the vehicle ignores us (HEARTBEAT aside): a timeout that says why
    proc = gcs(vehicle.gcs_port, "--retries", "1", "param", "get", "POS_KP", timeout_s=0.3)
    assert proc.returncode == 3
    assert "it probably needs --signing-key" in one_line_error(proc)
    wrong = tmp_path / "wrong"
    wrong.write_text("ab" * 32)
    proc = gcs(vehicle.gcs_port, "--signing-key", str(wrong), "--retries", "1",
               "param", "get", "POS_KP", timeout_s=0.3)
    assert proc.returncode == 3
    assert "wrong --signing-key?" in one_line_error(proc)
    bad = tmp_path / "bad"
    bad.write_text("not a key")
    proc = gcs(vehicle.gcs_port, "--signing-key", str(bad), "param", "get", "POS_KP")
    assert proc.returncode == 2
    assert "must be 32 raw bytes or 64 hex characters" in one_line_error(proc)
