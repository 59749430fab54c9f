"""The lockstep step's Python work split as the two processes do it, in one process, no
sockets: what each side must do between receiving and sending (the lockstep's critical path)
and what it does while it waits for its peer.

One kernel for ``tools.bench``'s critical-path row and ``tools.ab_lockstep --split``; the
latter runs this file against another revision's product code (loaded by path, that tree on
PYTHONPATH), so it imports only what every revision since the sensor loop has, and asks for
the simulator's background work only where it exists.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from array import array
from dataclasses import replace


def critical_path(steps: int, repeats: int = 1, flight_log: bool = True) -> dict:
    """Microseconds per step on smesc-tune (SMESC on, on the sensors as quad-sitl flies it):
    ``sim_us``, ``sim_background_us``, ``autopilot_us``, ``autopilot_background_us`` (with
    ``flight_log`` the ULog at its rates, to a file, is in the autopilot's background and
    also shown alone: ``flight_log_us``) and the flight's ``flight_sha256``. With ``repeats``
    > 1 the same flight is flown that many times and each step's fastest time is kept (the
    code's cost, not the machine's other work: the flights are identical)."""
    from pymavlink.dialects.v20 import common as mavlink

    from autopilot.mavlink.simlink_client import decode_sim_datagram
    from autopilot.vehicle.flight_stack import FlightStack
    from params.schema import ParamSchema
    from params.store import ParamStore
    from simlink.contract.scenario import load_scenario
    from simlink.contract.wire import FrameParser, Mavlink2Encoder
    from simlink.hil_sensors import SensorFrames
    from simlink.simulator import Simulator

    scenario = replace(load_scenario("smesc-tune"), duration_s=steps * 1e-3)
    perf = time.perf_counter
    best = None
    for _ in range(repeats):
        store = ParamStore(ParamSchema.load())
        store.set("SMESC_EN", 1)
        sim, stack = Simulator(scenario), FlightStack(store, scenario, log_steps=steps)
        frames = SensorFrames(sim)
        frames_background = getattr(frames, "background", None)    # (newer revisions only)
        logger = _flight_logger(stack, store) if flight_log else None
        sim_enc, ap_enc = Mavlink2Encoder(1, 0), Mavlink2Encoder(1, 1)
        sim_parser, ap_parser = FrameParser(), FrameParser()
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        times = [array("d", bytes(8 * steps)) for _ in range(5)]
        sim_crit, sim_bg, ap_crit, ap_bg, log_bg = times
        datagram = frames.datagram(sim_enc)
        for i in range(steps):
            t0 = perf()
            state, sensor, gps, _ = decode_sim_datagram(ap_parser, datagram, mav)
            answer = ap_enc.encode_hil_actuator_controls(stack.control_step(state, sensor, gps))
            t1 = perf()
            stack.finish_step()
            t_log = perf()
            if logger is not None:
                logger.on_step(sensor.time_usec)
            t2 = perf()
            reply = sim_parser.parse_actuator_controls(answer)
            sim.step(reply.controls[:4], bool(reply.mode & 128))
            datagram = frames.datagram(sim_enc)
            t3 = perf()
            sim.background()           # as quad-sim does after sending
            if frames_background is not None:
                frames_background(sim_enc)
            t4 = perf()
            ap_crit[i], ap_bg[i], log_bg[i] = t1 - t0, t2 - t1, t2 - t_log
            sim_crit[i], sim_bg[i] = t3 - t2, t4 - t3
        if logger is not None:
            logger.close()
        best = times if best is None else [array("d", map(min, a, b)) for a, b in zip(best, times)]
    scale = 1e6 / steps
    sim_crit, sim_bg, ap_crit, ap_bg, log_bg = (sum(t) * scale for t in best)
    result = {"sim_us": sim_crit, "sim_background_us": sim_bg, "autopilot_us": ap_crit,
              "autopilot_background_us": ap_bg, "flight_sha256": sim.flight_sha256()}
    if flight_log:
        result["flight_log_us"] = log_bg
    return result


def _flight_logger(stack, store):
    from autopilot.logger.flight_log import FlightLogger
    from autopilot.logger.log_directory import LogDirectory
    from autopilot.main import log_info

    return FlightLogger(stack, store, LogDirectory(tempfile.mkdtemp(prefix="bench-ulog-")),
                        log_info(1), 1)


if __name__ == "__main__":
    # tools.ab_lockstep --split: STEPS, 3 repeats, no flight log; one JSON line
    print(json.dumps(critical_path(int(sys.argv[1]), 3, flight_log=False)))
