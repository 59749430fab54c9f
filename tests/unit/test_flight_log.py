"""The onboard logger (autopilot/logger/flight_log.py) over in-process flights, read back
with pyulog: every topic and field, PX4's rates on simulated time, the params and their
changes, the logged texts, a simulator restart, a full disk, and a flight it leaves as it was."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from autopilot.core.control import AXES
from autopilot.logger import topics
from autopilot.logger.flight_log import TICK_US, FlightLogger
from autopilot.logger.log_directory import LogDirectory
from autopilot.sitl.inprocess import fly_in_process
from autopilot.vehicle.flight_stack import FlightStack
from params.names import GAIN_PARAMS
from params.schema import ParamSchema, ParamType
from params.store import ParamStore
from simlink.contract.px4 import SEV_WARNING
from simlink.contract.scenario import load_scenario
from simlink.contract.wire import HilStateQuaternion
from simlink.simulator import trajectory_sha256

pyulog = pytest.importorskip("pyulog", reason="pyulog (the [test] extra) reads the logs")

INFO = [("sys_name", "PX4", None), ("ver_sw_release", 0x01100000, "uint32_t")]


def logged_flight(out, scenario_name: str, seconds: float, smesc: bool = False, on_step=None):
    """Fly ``scenario_name`` for ``seconds`` in process with the logger; (log, sim, stack)."""
    store = ParamStore(ParamSchema.load())
    if smesc:
        store.set("SMESC_EN", 1)
    scenario = replace(load_scenario(scenario_name), duration_s=seconds)
    stack = FlightStack(store, scenario)
    logger = FlightLogger(stack, store, LogDirectory(out), INFO, system_id=1)

    def after_step(t_us: int) -> None:
        logger.on_step(t_us)
        if on_step is not None:
            on_step(t_us, store, logger)

    sim, stack = fly_in_process(scenario, store, stack=stack, after_step=after_step)
    logger.close()
    return pyulog.ULog(str(out / "flight.ulg")), sim, stack


@pytest.fixture(scope="module")
def smesc_flight(tmp_path_factory):
    """6 s of smesc-tune with SMESC on; a param set and a text logged at 2 s."""
    def at_two_seconds(t_us, store, logger):
        if t_us == 2_000_000:
            store.set("MPC_XY_CRUISE", 3.5)
            logger.log_text(SEV_WARNING, "probe text")
    return logged_flight(tmp_path_factory.mktemp("smesc"), "smesc-tune", 6.0, smesc=True,
                         on_step=at_two_seconds)


def columns(topic) -> list[str]:
    names = []
    for type_text, name in topic.fields:
        count = int(type_text.split("[")[1][:-1]) if "[" in type_text else 0
        names += [f"{name}[{i}]" for i in range(count)] if count else [name]
    return names


def test_every_topic_and_field_is_logged(smesc_flight):
    log, _, _ = smesc_flight
    assert not log.file_corruption
    assert sorted(d.name for d in log.data_list) == sorted(t.name for t in topics.TOPICS)
    for topic in topics.TOPICS:
        assert list(log.get_dataset(topic.name).data) == columns(topic), topic.name


def test_timestamps_are_simulated_time_monotonic_at_the_logger_rates(smesc_flight):
    log, _, _ = smesc_flight
    assert log.start_timestamp == 0                  # the first sim frame, t = 0
    expected_period_us = {"vehicle_attitude": TICK_US, "actuator_outputs": TICK_US,
                          "vehicle_local_position": 2 * TICK_US, "battery_status": 10 * TICK_US,
                          "vehicle_global_position": 10 * TICK_US}
    for data in log.data_list:
        stamps = data.data["timestamp"].astype(np.int64)
        assert np.all(np.diff(stamps) > 0), data.name
        assert stamps[0] >= 0 and stamps[-1] < 6_000_000, data.name
        if data.name in expected_period_us:
            assert set(np.diff(stamps)) == {expected_period_us[data.name]}, data.name
    # 6 s at 50 Hz; the state is that of the sim frame sampled
    attitude = log.get_dataset("vehicle_attitude").data
    assert len(attitude["timestamp"]) == 300
    assert np.array_equal(attitude["timestamp"], attitude["timestamp_sample"])


def test_values_are_the_flight_stack_state(smesc_flight):
    log, sim, stack = smesc_flight
    attitude = log.get_dataset("vehicle_attitude").data
    q = np.stack([attitude[f"q[{i}]"] for i in range(4)]).astype(np.float64)
    assert np.allclose(np.linalg.norm(q, axis=0), 1.0, atol=1e-6)
    position = log.get_dataset("vehicle_local_position").data
    setpoint = log.get_dataset("vehicle_local_position_setpoint").data
    # smesc-tune hovers at 5 m (z = -5 m) in attitude mode (no horizontal position set-point:
    # NaN, as PX4 logs it); SMESC's altitude excitation is part of the set-point flown
    assert position["z"][-1] == pytest.approx(stack.last_estimate.position_ned_m[2], abs=0.2)
    assert -5.0 - 1.0 - stack.params.get("SMESC_EXC_ALT") < setpoint["z"][-1] < -4.0
    assert np.isnan(setpoint["x"][-1]) and np.isnan(setpoint["vx"][-1])
    outputs = log.get_dataset("actuator_outputs").data
    assert set(outputs["noutputs"]) == {4}
    assert 0.3 < outputs["output[0]"][-1] < 0.8 and outputs["output[4]"][-1] == 0.0
    status = log.get_dataset("vehicle_status").data
    assert status["arming_state"][-1] == topics.ARMING_STATE_ARMED
    battery = log.get_dataset("battery_status").data
    assert battery["remaining"][0] == pytest.approx(1.0, abs=1e-4)
    assert battery["remaining"][-1] < battery["remaining"][0]     # drained in flight


def test_smesc_status_follows_the_session(smesc_flight):
    log, _, stack = smesc_flight
    smesc = log.get_dataset("smesc_status").data
    assert smesc["active"][-1] == 1 and smesc["axes"][-1] != 0
    session = stack.autotune_session()
    for i, axis in enumerate(AXES):
        record = session.records.get(axis)
        if record is None or not record.cost_history:
            continue
        assert smesc[f"updates[{i}]"][-1] == len(record.cost_history)
        assert smesc[f"cost_j[{i}]"][-1] == pytest.approx(record.cost_history[-1], rel=1e-6)
        # the gains logged are the ones SMESC wrote with that update (within the param range)
        for column, name, gain in zip(("kp", "ki", "kd"), GAIN_PARAMS[axis], record.gains_history[-1]):
            defn = stack.params.schema[name]
            written = min(max(gain, float(defn.min)), float(defn.max))
            assert smesc[f"{column}[{i}]"][-1] == pytest.approx(written, rel=1e-6), name
    assert max(smesc[f"updates[{i}]"][-1] for i in range(4)) > 0, "no SMESC update in 6 s"


def test_params_at_start_and_their_changes(smesc_flight):
    log, _, stack = smesc_flight
    schema = stack.params.schema
    assert set(log.initial_parameters) == {d.name for d in schema}
    for d in schema:
        value = log.initial_parameters[d.name]
        if d.type is ParamType.INT32:
            assert value == (1 if d.name == "SMESC_EN" else d.default) and isinstance(value, int)
        else:
            assert value == pytest.approx(d.default, rel=1e-7)
    changes = {(name, t) for t, name, _ in log.changed_parameters}
    # set after the 2 s step was logged: stamped with the next tick's samples
    assert ("MPC_XY_CRUISE", 2_000_000 + TICK_US) in changes
    # SMESC's gain writes are param changes in flight, as PX4 logs them
    gains = {name for names in GAIN_PARAMS.values() for name in names}
    assert gains & {name for name, _ in changes}


def test_texts_are_logged(smesc_flight):
    log, _, _ = smesc_flight
    texts = [(m.log_level_str(), m.timestamp, m.message) for m in log.logged_messages]
    assert ("WARNING", 2_000_000, "probe text") in texts


def test_the_logger_leaves_the_flight_as_it_was(tmp_path):
    _, logged_sim, _ = logged_flight(tmp_path, "paper-step", 2.0)
    plain_sim, _ = fly_in_process(replace(load_scenario("paper-step"), duration_s=2.0),
                                  ParamStore(ParamSchema.load()))
    assert trajectory_sha256(logged_sim.record) == trajectory_sha256(plain_sim.record)


def test_the_same_flight_logs_the_same_bytes(tmp_path):
    log, _, _ = logged_flight(tmp_path / "a", "takeoff-hold", 1.0)
    logged_flight(tmp_path / "b", "takeoff-hold", 1.0)
    assert (tmp_path / "a" / "flight.ulg").read_bytes() == (tmp_path / "b" / "flight.ulg").read_bytes()
    # takeoff-hold flies the position loops: a horizontal position set-point is logged
    setpoint = log.get_dataset("vehicle_local_position_setpoint").data
    assert not np.isnan(setpoint["x"]).any() and not np.isnan(setpoint["vx"]).any()


def _frame(t_us: int) -> HilStateQuaternion:
    return HilStateQuaternion(t_us, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 473977420, 85455940,
                              488000, 0, 0, 0, 0, 0, 0, 0, 0)


def test_a_simulator_restart_starts_a_new_log(tmp_path):
    store = ParamStore(ParamSchema.load())
    stack = FlightStack(store)
    directory = LogDirectory(tmp_path)
    logger = FlightLogger(stack, store, directory, INFO, system_id=1)
    for t_us in list(range(0, 500_000, 1000)) + list(range(0, 300_000, 1000)):
        stack.handle_sim_frame(_frame(t_us), None)
        logger.on_step(t_us)
    logger.close()
    assert stack.restarts == 1 and logger.logs_started == 2
    entries = directory.entries()
    archived = tmp_path / "log" / "flight-0001.ulg"
    assert archived.is_file() and (tmp_path / "flight.ulg").is_file()
    first, second = pyulog.ULog(str(archived)), pyulog.ULog(str(tmp_path / "flight.ulg"))
    assert len(entries) == 1      # closed: only the archived one is listed
    assert first.last_timestamp == 480_000 and second.start_timestamp == 0
    for log in (first, second):
        for data in log.data_list:
            assert np.all(np.diff(data.data["timestamp"].astype(np.int64)) > 0)


def test_a_full_disk_stops_the_log_not_the_vehicle(tmp_path):
    store = ParamStore(ParamSchema.load())
    stack = FlightStack(store)
    logger = FlightLogger(stack, store, LogDirectory(tmp_path), INFO, system_id=1)
    stack.handle_sim_frame(_frame(0), None)
    logger.on_step(0)

    def full(_data):
        raise OSError(28, "No space left on device")
    logger.file.write = full
    for t_us in range(1000, 100_000, 1000):
        stack.handle_sim_frame(_frame(t_us), None)
        logger.on_step(t_us)
    logger.log_text(SEV_WARNING, "after the failure")
    logger.close()
    assert not logger.enabled and logger.file is None
    assert [e.text for e in stack.events if e.text.startswith("Logging stopped")]
    assert stack.steps == 100
