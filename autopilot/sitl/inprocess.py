"""Fly a scenario without processes or sockets, through exactly the SITL's code.

Each step goes simulator → MAVLink bytes → autopilot → MAVLink bytes → simulator, with the
same encoder/parser, estimator, flight stack and physics as the two-process SITL, so a
flight here is bit-identical to the same flight over UDP (a test checks it). Useful for
tuning, batch experiments and fast tests; the SITL remains the product.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from autopilot.mavlink.simlink_client import decode_sim_datagram
from autopilot.vehicle.flight_stack import FlightStack
from simlink.contract.airframe import NOMINAL, QuadrotorParams
from simlink.contract.geodesy import Home
from simlink.contract.scenario import Scenario
from simlink.contract.wire import (
    MAV_MODE_FLAG_SAFETY_ARMED,
    FrameParser,
    Mavlink2Encoder,
)
from simlink.hil_sensors import SensorFrames
from simlink.sensors import SensorParams
from simlink.simulator import Simulator

if TYPE_CHECKING:
    from params.store import ParamStore


def on_the_state_loop(scenario: Scenario, params: ParamStore) -> Scenario:
    """``scenario`` on the paper's measured-state model (its §4.1; ``quad-sim --state``), with
    ``params``' SYS_EST_SRC set to 0 (State): the loop the batch evaluator and PSO fly, so the
    campaigns and the Monte Carlo soak that compare with them fly it too (docs/estimation.md)."""
    params.set("SYS_EST_SRC", 0)
    return replace(scenario, sensors=False)


def fly_in_process(scenario: Scenario, params: ParamStore, airframe: QuadrotorParams = NOMINAL,
                   home: Home = Home(), system_id: int = 1,
                   stack: FlightStack | None = None, sensors: bool | None = None,
                   after_step: Callable[[int], None] | None = None,
                   sensor_params: SensorParams | None = None,
                   ) -> tuple[Simulator, FlightStack]:
    """Run ``scenario`` to its end; returns the simulator (truth record) and the stack.
    ``sensors`` (default: the scenario's, true unless it says ``sensors: false``) serves the
    simulator's sensor mode, as ``quad-sim`` does by default; the stack then needs SYS_EST_SRC
    1 (its default), the state mode SYS_EST_SRC 0 (:func:`on_the_state_loop`). ``after_step(time_usec)``
    runs after each step, as the process's streams and logger do. ``sensor_params`` replaces
    the sensor models' magnitudes (default: :class:`SensorParams`, what quad-sim serves)."""
    sim = Simulator(scenario, airframe, home)
    served = scenario.sensors if sensors is None else sensors
    frames = SensorFrames(sim, sensor_params or SensorParams()) if served else None
    if stack is None:
        stack = FlightStack(params, scenario, airframe, home, log_steps=scenario.step_count)
    sim_encoder = Mavlink2Encoder(system_id, 0)       # PX4's simulator uses component 0
    ap_encoder = Mavlink2Encoder(system_id, 1)
    sim_parser, ap_parser = FrameParser(), FrameParser()
    # each side decodes the usual datagram with the direct decoder its process uses (the
    # processes fall back to the general parser for anything else; nothing else comes here)
    mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=1)
    for _ in range(scenario.step_count):
        if frames is None:
            pair = ap_parser.parse_sim_frame(sim_encoder.encode_sim_datagram(*sim.measure()))
            assert pair is not None, "the sim frame did not decode"
            reply = stack.handle_sim_frame(*pair)
        else:
            state, sensor, gps, _ = decode_sim_datagram(ap_parser, frames.datagram(sim_encoder), mav)
            reply = stack.handle_sim_frame(state, sensor, gps)
        if after_step is not None:
            after_step(reply.time_usec)
        controls = sim_parser.parse_actuator_controls(ap_encoder.encode_hil_actuator_controls(reply))
        assert controls is not None, "the actuator controls did not decode"
        sim.step(controls.controls[:4], bool(controls.mode & MAV_MODE_FLAG_SAFETY_ARMED))
    stack.end_autotune()     # as the process does when it stops: keep the best gains
    return sim, stack
