"""Real, unmodified ground-station clients against the running SITL, with their default settings:
MAVProxy (headless, on the GCS link) and MAVSDK-Python 4.x (the native binding, on the API link).
Each lists the params, sets a gain that the autopilot then flies with, and arms / takes off /
lands. A separate pymavlink GCS (the harness's ``LiveVehicle.gcs``) checks what the vehicle did."""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from autopilot.testing.live_vehicle import LiveVehicle
from autopilot.testing.procs import free_udp_port
from params.qgc_file import import_qgc
from params.schema import ParamSchema, ParamType
from params.store import ParamStore

MAV = mavutil.mavlink
SCHEMA = ParamSchema.load()
N_PARAMS = len(SCHEMA)
SPEED_FACTOR = 3.0          # simulated seconds per wall second: flights of a few seconds
NEW_ROLL_KP = 0.3


def param_value(vehicle: LiveVehicle, name: str) -> float:
    """The vehicle's value of ``name``, read by the harness's own pymavlink GCS."""
    return vehicle.param_value(name)


@contextlib.asynccontextmanager
async def mavsdk_autopilot(sdk, port: int):
    """A MAVSDK ground-station instance listening on ``udpin://127.0.0.1:port``, and the
    autopilot it discovered there; the instance closes when the block ends."""
    config = sdk.Configuration.create_with_component_type(sdk.ComponentType.GROUND_STATION)
    async with sdk.Mavsdk(config) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await mavsdk.first_autopilot(timeout_s=10.0)
        assert system is not None, "MAVSDK discovered no autopilot"
        yield system


def mavsdk_vehicle(procs, path, **options):
    """MAVSDK-Python 4.x (the test is skipped without it) and a LiveVehicle whose API link
    streams to a fresh port, as PX4 SITL's streams to the port MAVSDK listens on (udpin,
    14540 + N): (the ``mavsdk.asyncio`` module, the port, the vehicle)."""
    sdk = pytest.importorskip("mavsdk.asyncio",
                              reason="MAVSDK-Python 4.x (mavsdk.asyncio) is not installed")
    port = free_udp_port()
    return sdk, port, LiveVehicle(procs, path, api_remote_port=port, **options)


async def first(generator, condition, timeout_s: float, what: str):
    """The first item of a MAVSDK subscription that meets ``condition``, within ``timeout_s``."""
    async def scan():
        async for item in generator:
            if condition(item):
                return item
    try:
        return await asyncio.wait_for(scan(), timeout_s)
    except TimeoutError:
        raise AssertionError(f"MAVSDK: no {what} within {timeout_s} s") from None


def drain(vehicle: LiveVehicle) -> None:
    """Drop what the harness link buffered while a client flew: later checks see fresh data."""
    while vehicle.gcs.recv_match(blocking=False) is not None:
        pass


def latest_altitude(vehicle: LiveVehicle) -> float:
    drain(vehicle)
    msg = vehicle.recv("LOCAL_POSITION_NED", 3)
    assert msg is not None
    return -msg.z


def assert_steady_hover(vehicle: LiveVehicle, altitude_m: float, seconds: float = 1.0) -> None:
    """Level for ``seconds`` of simulated time and near ``altitude_m`` (the gains fly it; the
    default altitude loop overshoots a 2.5 m take-off by ~0.55 m, its integral wound up)."""
    drain(vehicle)
    start = None
    while True:
        att = vehicle.recv("ATTITUDE", 3)
        assert att is not None
        assert abs(att.roll) < math.radians(3) and abs(att.pitch) < math.radians(3), att
        start = att.time_boot_ms if start is None else start
        if (att.time_boot_ms - start) * 1e-3 >= seconds:
            break
    assert abs(latest_altitude(vehicle) - altitude_m) < 0.75


# -- MAVProxy ------------------------------------------------------------------------------

class MavproxyConsole:
    """``mavproxy.py`` as a person runs it in a terminal: commands on stdin, text on stdout."""

    def __init__(self, procs, workdir: Path, gcs_port: int):
        workdir.mkdir(parents=True, exist_ok=True)
        # HOME in the test folder: no user ~/.mavinit.scr or ~/.mavproxy/ takes part, nothing
        # is written outside tmp_path
        env = dict(os.environ, HOME=str(workdir), PYTHONUNBUFFERED="1")
        self.proc = procs.start(
            [sys.executable, "-m", "MAVProxy.mavproxy", "--master", f"udpout:127.0.0.1:{gcs_port}",
             "--state-basedir", str(workdir)],
            workdir / "mavproxy.stderr", stdout=subprocess.PIPE, stdin=subprocess.PIPE,
            env=env, cwd=workdir)
        self.stderr_path = workdir / "mavproxy.stderr"
        self.transcript = open(workdir / "mavproxy.stdout", "w")
        self.text = ""
        self.cursor = 0       # where the last command was typed
        self._cond = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.transcript.write(line)
            self.transcript.flush()
            with self._cond:
                self.text += line
                self._cond.notify_all()

    def send(self, line: str) -> None:
        """Type ``line``; what MAVProxy prints from now on is searched by :meth:`expect`."""
        with self._cond:
            self.cursor = len(self.text)
        self.transcript.write(f"<<< {line}\n")
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout_s: float = 10.0) -> re.Match:
        """Output matching ``pattern`` since the last command was typed (in any order: text
        from STATUSTEXT, COMMAND_ACK and HEARTBEAT mode changes interleave)."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                match = regex.search(self.text, self.cursor)
                if match is not None:
                    return match
                remaining = deadline - time.monotonic()
                if remaining <= 0 or (self.proc.poll() is not None and not self._reader.is_alive()):
                    raise AssertionError(
                        f"MAVProxy never printed {pattern!r}; it said:\n{self.text[-3000:]}\n"
                        f"stderr:\n{self.stderr_path.read_text()[-2000:]}")
                self._cond.wait(min(remaining, 0.2))

    def close(self) -> None:
        try:
            self.proc.stdin.close()       # EOF on the console: MAVProxy shuts down
        except OSError:
            pass
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            pass                          # the registry kills it by PID at teardown
        self._reader.join(2)
        self.transcript.close()


def test_mavproxy_params_gain_and_flight(procs, tmp_path):
    pytest.importorskip("MAVProxy", reason="MAVProxy is not installed (pip install -e '.[test]')")
    vehicle = LiveVehicle(procs, tmp_path / "vehicle", speed_factor=SPEED_FACTOR)
    mp = MavproxyConsole(procs, tmp_path / "mavproxy", vehicle.gcs_port)
    try:
        # on connect MAVProxy recognises a PX4 vehicle and downloads every param (its FTP
        # request is NAKed, it falls back to PARAM_REQUEST_LIST)
        mp.expect(r"Detected vehicle 1:1", 20)
        assert int(mp.expect(r"Received (\d+) parameters", 20).group(1)) == N_PARAMS
        mp.send("param show ALT_KP")
        shown = float(mp.expect(r"ALT_KP\s+(\S+)").group(1))
        assert shown == pytest.approx(param_value(vehicle, "ALT_KP"))
        assert shown == pytest.approx(SCHEMA["ALT_KP"].default)

        # a gain, set from MAVProxy's console, is the vehicle's value (and persists)
        mp.send(f"param set ATT_ROLL_KP {NEW_ROLL_KP}")
        deadline = time.monotonic() + 5
        while abs(param_value(vehicle, "ATT_ROLL_KP") - NEW_ROLL_KP) > 1e-6:
            assert time.monotonic() < deadline, "ATT_ROLL_KP never changed"
        store = ParamStore(SCHEMA)
        import_qgc(store, vehicle.param_file)
        assert store.get("ATT_ROLL_KP") == pytest.approx(NEW_ROLL_KP)
        mp.send("param fetch ATT_ROLL_KP")      # MAVProxy reads it back from the vehicle
        assert float(mp.expect(r"ATT_ROLL_KP = (\S+)").group(1)) == pytest.approx(NEW_ROLL_KP)

        # arm / take off / land with MAVProxy's own commands. ``takeoff 2`` sends 2 m AMSL in
        # param 7, which PX4 raises to home + MIS_TAKEOFF_ALT ("Using minimum takeoff altitude").
        # (MAVProxy 1.8.7x's ``mode NAME`` fails for PX4 before sending anything:
        # "required argument is not a float", so landing is MAVProxy's ``long NAV_LAND``.)
        mp.send("arm throttle")
        mp.expect(r"COMPONENT_ARM_DISARM: ACCEPTED")
        assert vehicle.recv("HEARTBEAT", 5, lambda m: m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED)
        mp.send("takeoff 2")
        mp.expect(r"NAV_TAKEOFF: ACCEPTED")
        mp.expect(r"Using minimum takeoff altitude")
        takeoff_alt = SCHEMA["MIS_TAKEOFF_ALT"].default
        assert vehicle.wait_altitude(takeoff_alt, 0.15, 20) is not None, "did not climb"
        mp.expect(r"AP: Takeoff complete", 10)
        # then PX4's AUTO.LOITER (4, 3), as the harness sees it
        assert vehicle.recv("HEARTBEAT", 5, lambda m: m.custom_mode == (4 << 16 | 3 << 24))
        # hovering on the gains in effect, ATT_ROLL_KP = 0.3 among them
        assert_steady_hover(vehicle, takeoff_alt)
        mp.send("long MAV_CMD_NAV_LAND")
        mp.expect(r"NAV_LAND: ACCEPTED")
        mp.expect(r"Mode LAND")
        landed = vehicle.recv("HEARTBEAT", 30,
                              lambda m: not m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED)
        assert landed is not None, "did not land and disarm"
        mp.expect(r"DISARMED", 10)
        assert latest_altitude(vehicle) < 0.1
    finally:
        mp.close()
    # the console's telemetry log is in the test folder, not the repository
    assert (tmp_path / "mavproxy" / "mav.tlog").stat().st_size > 0


# -- MAVSDK-Python -------------------------------------------------------------------------

def test_mavsdk_params_gain_and_flight(procs, tmp_path):
    sdk, port, vehicle = mavsdk_vehicle(procs, tmp_path / "vehicle", speed_factor=SPEED_FACTOR)
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.telemetry import FlightMode, LandedState

    target_alt = 2.0

    async def harness(fn, *args):
        return await asyncio.get_running_loop().run_in_executor(None, fn, *args)

    async def fly():
        async with mavsdk_autopilot(sdk, port) as system:
            assert (await system.autopilot_type()).name == "PX4"
            param, action = ParamAsync(system), ActionAsync(system)
            telemetry = TelemetryAsync(system)

            # params: the whole list (PARAM_REQUEST_LIST), one read, one set
            every = await param.get_all_params()
            names = {p.name for p in every.float_params} | {p.name for p in every.int_params}
            assert names == {d.name for d in SCHEMA}
            assert {p.name for p in every.int_params} == {
                d.name for d in SCHEMA if d.type == ParamType.INT32}
            alt_kp = await param.get_param_float("ALT_KP")
            assert alt_kp == pytest.approx(await harness(param_value, vehicle, "ALT_KP"))
            await param.set_param_float("ATT_ROLL_KP", NEW_ROLL_KP)
            assert await param.get_param_float("ATT_ROLL_KP") == pytest.approx(NEW_ROLL_KP)
            assert await harness(param_value, vehicle, "ATT_ROLL_KP") == pytest.approx(NEW_ROLL_KP)
            # PX4's take-off altitude is a param: MAVSDK sets MIS_TAKEOFF_ALT
            await action.set_takeoff_altitude(target_alt)
            takeoff_alt = await harness(param_value, vehicle, "MIS_TAKEOFF_ALT")
            assert takeoff_alt == pytest.approx(target_alt)

            # what MAVSDK's takeoff_and_land example waits for before arming
            await first(telemetry.subscribe_health(),
                        lambda h: h.is_global_position_ok and h.is_home_position_ok
                        and h.is_armable, 10, "healthy, armable state")
            home = await first(telemetry.subscribe_home(), lambda h: True, 5, "home position")
            assert home.relative_altitude_m == pytest.approx(0.0)

            await action.arm()
            await first(telemetry.subscribe_armed(), bool, 5, "armed state")
            await action.takeoff()      # MAV_CMD_NAV_TAKEOFF, NaN altitude: MIS_TAKEOFF_ALT
            position = await first(telemetry.subscribe_position(),
                                   lambda p: abs(p.relative_altitude_m - target_alt) < 0.15,
                                   20, f"relative altitude {target_alt} m")
            assert abs(position.absolute_altitude_m - home.absolute_altitude_m - target_alt) < 0.2
            await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 10,
                        "HOLD after takeoff")
            await first(telemetry.subscribe_in_air(), bool, 5, "in-air state")
            # the harness sees a steady hover there, on the new gain
            await harness(assert_steady_hover, vehicle, target_alt)

            await action.land()
            await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.LAND, 5,
                        "LAND mode")
            await first(telemetry.subscribe_armed(), lambda armed: not armed, 30,
                        "disarm after landing")
            await first(telemetry.subscribe_landed_state(),
                        lambda s: s == LandedState.ON_GROUND, 5, "on-ground state")
            position = await telemetry.position()
            assert abs(position.relative_altitude_m) < 0.1

    asyncio.run(asyncio.wait_for(fly(), 90))
    assert latest_altitude(vehicle) < 0.1
