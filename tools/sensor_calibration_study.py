"""What limits the sensor loop's attitude accuracy (issue 21, docs/estimation.md): the default
sensors (calibrated) against the first increment's (raw turn-on biases), step by step.

Each row flies takeoff-hold and paper-step in-process (``fly_in_process``, bit for bit the two
processes' flight) with the default gains, seeds 1-3, on one set of sensor residuals and the
filter's priors, and prints the estimator's attitude RMS against the truth (metrics.json's
``estimator.attitude_rms_deg``) per seed, and the tilt and heading RMS of seed 1:

    python -m tools.sensor_calibration_study [--seeds 1,2,3]

The rows: the first increment (accelerometer turn-on σ 0.1 m/s², magnetometer hard iron 5 mG,
gyro turn-on 0.5 °/s, the filter's priors for those), then one calibration at a time, then the
filter's priors for calibrated sensors (the default). The first increment's priors are set by
replacing the filter's module constants for the run (this tool only).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace

import autopilot.core.ins_filter as ins_filter
from autopilot.sitl.inprocess import fly_in_process
from autopilot.tuning.report import estimator_metrics
from autopilot.vehicle.flight_stack import ESTIMATE_LOG_COLUMNS
from params.schema import ParamSchema
from params.store import ParamStore
from simlink.contract.scenario import load_scenario
from simlink.sensors import ImuParams, MagParams, SensorParams

RAW = {"accel": 0.1, "mag": 5.0e-3, "gyro": 8.7e-3}
# the first increment's priors: tilt 1°, heading 5°, gyro bias 0.01 rad/s, hard iron 0.03 rad
FIRST_PRIORS = {"INIT_TILT_RAD": math.radians(1.0), "INIT_HEADING_RAD": math.radians(5.0),
                "INIT_GYRO_BIAS_RAD_S": 0.01, "MAG_HEADING_BIAS_RAD": 0.03}
ROWS = (
    ("first increment: raw turn-on biases", RAW, True),
    ("magnetometer calibrated (no hard iron)", {**RAW, "mag": 0.0}, True),
    ("+ accelerometer calibrated (0.01 m/s²)", {**RAW, "mag": 0.0, "accel": 0.01}, True),
    ("+ gyro calibrated at rest (4e-4 rad/s)", {"mag": 0.0, "accel": 0.01, "gyro": 4.0e-4}, True),
    ("+ the filter's priors for calibrated sensors (default)", {"mag": 0.0, "accel": 0.01, "gyro": 4.0e-4},
     False),
)


def sensor_params(sigmas: dict) -> SensorParams:
    imu = replace(ImuParams(), accel_bias_turn_on_sigma_m_s2=sigmas["accel"],
                  gyro_bias_turn_on_sigma_rad_s=sigmas["gyro"])
    return SensorParams(imu=imu, mag=replace(MagParams(), bias_turn_on_sigma_gauss=sigmas["mag"]))


def fly(scenario_name: str, seed: int, sensors: SensorParams) -> dict:
    scenario = replace(load_scenario(scenario_name), seed=seed, sensors=True)
    store = ParamStore(ParamSchema.load())
    store.set("SYS_EST_SRC", 1)
    sim, stack = fly_in_process(scenario, store, sensor_params=sensors)
    return estimator_metrics(sim.record, stack.estimate_log, list(ESTIMATE_LOG_COLUMNS))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", default="1,2,3", help="comma-separated seeds (default 1,2,3)")
    args = parser.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    defaults = {name: getattr(ins_filter, name) for name in FIRST_PRIORS}
    print("| sensors and priors | takeoff-hold attitude RMS (°), seeds " + ", ".join(map(str, seeds))
          + " | paper-step | seed 1 tilt / heading RMS (°), takeoff-hold; paper-step |")
    print("|---|---|---|---|")
    for label, sigmas, first_priors in ROWS:
        for name, value in (FIRST_PRIORS if first_priors else defaults).items():
            setattr(ins_filter, name, value)
        try:
            cells, detail = [], []
            for scenario_name in ("takeoff-hold", "paper-step"):
                runs = [fly(scenario_name, seed, sensor_params(sigmas)) for seed in seeds]
                cells.append(", ".join(f"{m['attitude_rms_deg']:.3f}" for m in runs))
                detail.append(f"{runs[0]['tilt_rms_deg']:.2f} / {runs[0]['yaw_rms_deg']:.2f}")
        finally:
            for name, value in defaults.items():
                setattr(ins_filter, name, value)
        print(f"| {label} | {cells[0]} | {cells[1]} | {'; '.join(detail)} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
