"""Where the sensor loop loses its D-gain margin (issue 21, "gain limits from the loop";
docs/estimation.md): the roll and pitch rate damping (ATT_ROLL_KD, ATT_PITCH_KD) against the
D-term low-pass filter (IMU_DGYRO_CUTOFF), flown on the vehicle's sensors.

Each cell flies takeoff-hold in-process (``fly_in_process``, bit for bit the two processes'
flight) with one axis's Kd raised, the other gains at their defaults, and reports the RMS of
that axis's true body rate over the hover at 3 m (t = 4-7 s, before the translation): about
0.015 rad/s while the loop is damped, ten to a hundred times that once the D term's filter lag
turns the damping into a rate oscillation; "lost" if the vehicle tilts past 60° or falls below
0.5 m. A row "state" flies the paper's measured-state model (SYS_EST_SRC 0: no filters).

    python -m tools.kd_margin_study [--axes roll,pitch] [--kd 0.3,0.4,...] [--cutoffs 20,30,40]

The paper's measured-state model (no filters) flies every Kd up to the params' max (0.6)
damped; the table shows where the default 20 Hz D-term filter takes that margin away.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace

import numpy as np

from autopilot.sitl.inprocess import fly_in_process
from params.schema import ParamSchema
from params.store import ParamStore
from simlink.contract.scenario import load_scenario
from simlink.simulator import RECORD_COLUMNS

COLUMNS = {name: index for index, name in enumerate(RECORD_COLUMNS)}
HOVER_S = (4.0, 7.0)
OSCILLATION_RAD_S = 0.1      # about six times the damped hover's rate RMS: an oscillation


def hover_rate_rms(axis: str, kd: float, cutoff_hz: float | None, duration_s: float = 7.0) -> float:
    """RMS of ``axis``'s true body rate over the hover (rad/s) on the sensors with the D-term
    filter at ``cutoff_hz`` (None: the paper's measured-state model, no filters); ``math.inf``
    if the vehicle was lost (tilt past 60° or below 0.5 m after the climb)."""
    scenario = replace(load_scenario("takeoff-hold"), duration_s=duration_s,
                       sensors=cutoff_hz is not None)
    store = ParamStore(ParamSchema.load())
    store.set(f"ATT_{axis.upper()}_KD", kd)
    if cutoff_hz is None:
        store.set("SYS_EST_SRC", 0)
    else:
        store.set("IMU_DGYRO_CUTOFF", cutoff_hz)
    sim, _ = fly_in_process(scenario, store)
    record = sim.record
    t = record[:, COLUMNS["t_s"]]
    tilt = np.maximum(np.abs(record[:, COLUMNS["roll_rad"]]), np.abs(record[:, COLUMNS["pitch_rad"]]))
    climbed = t >= HOVER_S[0]
    if np.any(tilt > math.radians(60.0)) or np.any(-record[climbed, COLUMNS["down_m"]] < 0.5):
        return math.inf
    hover = (t >= HOVER_S[0]) & (t < HOVER_S[1])
    rate = record[hover, COLUMNS[f"{axis}_rate_rad_s"]]
    return float(np.sqrt(np.mean(rate ** 2)))


def largest_damped(kds: list[float], rates: list[float]) -> float | None:
    """The largest Kd of the grid below which every Kd flies damped (None if the first does not)."""
    best = None
    for kd, rate in zip(kds, rates):
        if not rate < OSCILLATION_RAD_S:
            break
        best = kd
    return best


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--axes", default="roll,pitch", help="comma-separated (default roll,pitch)")
    parser.add_argument("--kd", default="0.3,0.35,0.4,0.45,0.5,0.55,0.6", help="the Kd grid")
    parser.add_argument("--cutoffs", default="20,30,40,state",
                        help="IMU_DGYRO_CUTOFF values (Hz), 'state' for the paper's model")
    args = parser.parse_args(argv)
    kds = [float(v) for v in args.kd.split(",")]
    cutoffs = [None if v == "state" else float(v) for v in args.cutoffs.split(",")]
    print("| axis | IMU_DGYRO_CUTOFF (Hz) | " + " | ".join(f"Kd {kd:g}" for kd in kds)
          + " | largest damped Kd |")
    print("|---|---|" + "---|" * len(kds) + "---|")
    for axis in args.axes.split(","):
        for cutoff in cutoffs:
            rates = [hover_rate_rms(axis, kd, cutoff) for kd in kds]
            cells = ["lost" if math.isinf(r) else f"{r:.3f}" for r in rates]
            best = largest_damped(kds, rates)
            label = "state (no filters)" if cutoff is None else f"{cutoff:g}"
            print(f"| {axis} | {label} | " + " | ".join(cells)
                  + f" | {'none' if best is None else f'{best:g}'} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
