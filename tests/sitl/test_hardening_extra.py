"""Hardening guarantees 4-6 through the real processes: arming refusals, adaptation under
adversarial settings and plant changes, and a bad-signature flood during flight."""

from __future__ import annotations

import json
import math
import os
import time

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from autopilot.testing.live_vehicle import LiveVehicle

MAV = mavutil.mavlink


def test_arming_refused_in_offboard_without_setpoints(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=4.0)
    mask = 0b0000_1111_1111_1000
    for _ in range(5):
        vehicle.gcs.mav.set_position_target_local_ned_send(0, 1, 1, MAV.MAV_FRAME_LOCAL_NED, mask,
                                                           0, 0, -2, 0, 0, 0, 0, 0, 0, 0, 0)
    ack = vehicle.command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    # more than COM_OF_LOSS_T (1 s) of simulated time, by the vehicle's clock: set-points stale
    start = vehicle.recv("ATTITUDE", 5)
    assert vehicle.recv("ATTITUDE", 10,
                        lambda m: m.time_boot_ms - start.time_boot_ms > 1200) is not None
    vehicle.drain()
    ack = vehicle.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == MAV.MAV_RESULT_TEMPORARILY_REJECTED
    assert vehicle.recv("STATUSTEXT", 3, lambda m: "Arming denied" in m.text) is not None
    hb = vehicle.recv("HEARTBEAT", 3)
    assert not hb.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED


def test_adversarial_smesc_and_a_mass_jump_stay_in_the_envelope(procs, tmp_path):
    """SMESC_K and β at their most aggressive bounds (K = 0.3, three times the paper's step;
    β = 0.001, a fiftieth of its band), and the
    vehicle 50 % heavier half-way through the tuning flight: the divergence guard reverts,
    every gain stays inside its bounds, the vehicle stays within 45°, never more than 2 m
    below the 5 m it holds nor more than 2 m above its highest climb (SMESC_EXC_ALT above
    it): the Monte Carlo tool's envelope."""
    import numpy as np
    import yaml

    from params.schema import ParamSchema
    from params.store import ParamStore, save_atomic
    from simlink.contract.scenario import resolve_scenario_path
    from simlink.simulator import RECORD_COLUMNS

    raw = yaml.safe_load(resolve_scenario_path("smesc-tune").read_text())
    raw["name"] = "smesc-tune-heavier"
    raw["vehicle_changes"] = [{"t_s": 10.0, "mass_scale": 1.5}]
    scenario = tmp_path / "heavier.yaml"
    scenario.write_text(yaml.safe_dump(raw))
    store = ParamStore(ParamSchema.load())
    store.set("SMESC_K", float(store.schema["SMESC_K"].max))
    store.set("SMESC_BETA", float(store.schema["SMESC_BETA"].min))
    params = tmp_path / "adversarial.params"
    save_atomic(store, params)

    out = tmp_path / "run"
    rc, _, stderr = procs.run_sitl(["--tuner", "smesc", "--tune-scenario", str(scenario),
                                    "--tune-duration", "24", "--params", str(params),
                                    "--duration", "2"], out)
    assert rc == 0, stderr
    smesc = json.loads((out / "smesc-tune" / "smesc.json").read_text())
    assert sum(axis["reverts"] for axis in smesc.values()) >= 1
    schema = ParamSchema.load()
    from params.names import GAIN_PARAMS
    for axis, entry in smesc.items():
        for gains in entry["gains_history"] + [entry["gains_final"]]:
            for name, gain in zip(GAIN_PARAMS[axis], gains):
                initial = entry["gains_initial"][GAIN_PARAMS[axis].index(name)]
                span = store.get("SMESC_SPAN")
                assert schema[name].min <= gain <= schema[name].max
                assert initial / span * (1 - 1e-6) <= gain <= initial * span * (1 + 1e-6)
    with np.load(out / "smesc-tune" / "trajectory.npz") as data:
        record = data["record"]
    col = {name: i for i, name in enumerate(RECORD_COLUMNS)}
    tilt = np.maximum(np.abs(record[:, col["roll_rad"]]), np.abs(record[:, col["pitch_rad"]]))
    assert tilt.max() < math.radians(45.0)
    altitude = -record[:, col["down_m"]]
    climb = float(store.get("SMESC_EXC_ALT"))
    assert altitude.min() > 5.0 - 2.0 and altitude.max() < 5.0 + climb + 2.0


def test_bad_signature_flood_does_not_disturb_the_flight(procs, tmp_path):
    key_file = tmp_path / "key"
    key = os.urandom(32)
    key_file.write_bytes(key)
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=2.0,
                      extra_ap_args=["--signing-key", str(key_file)])
    vehicle.gcs.setup_signing(key, sign_outgoing=True, link_id=1)
    assert vehicle.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == MAV.MAV_RESULT_ACCEPTED
    assert vehicle.command(MAV.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7)).result == MAV.MAV_RESULT_ACCEPTED
    assert vehicle.wait_altitude(2.5, 0.2, 20) is not None
    # 5000 wrongly signed commands and param sets, as fast as the socket takes them
    forger = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    forger.signing.secret_key = os.urandom(32)
    forger.signing.sign_outgoing = True
    forger.signing.link_id = 1
    forger.signing.timestamp = int((time.time() - 1420070400) * 100_000) + 10**9
    frames = [forger.param_set_encode(1, 1, b"ATT_ROLL_KP", 2.0, 9).pack(forger),
              forger.command_long_encode(1, 1, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196,
                                         0, 0, 0, 0, 0).pack(forger)]
    for i in range(5000):
        vehicle.gcs.write(frames[i % 2])
    vehicle.drain()
    # still flying, still armed, the gain untouched, the genuine GCS still obeyed
    assert vehicle.wait_altitude(2.5, 0.3, 5) is not None
    hb = vehicle.recv("HEARTBEAT", 3)
    assert hb.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED
    vehicle.gcs.mav.param_request_read_send(1, 1, b"ATT_ROLL_KP", -1)
    value = vehicle.recv("PARAM_VALUE", 3, lambda m: m.param_id == "ATT_ROLL_KP")
    assert value is not None and abs(value.param_value - 1.0) < 1e-6
    text = vehicle.recv("STATUSTEXT", 8, lambda m: m.text.startswith("Signing: dropped"))
    assert text is not None
