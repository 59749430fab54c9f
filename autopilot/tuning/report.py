"""Per-axis step metrics of a flown scenario, from the simulator's truth record (docs/model.md).

Windows, per axis, for the step at the first set-point:

* the *flight window* runs from the step to the next set-point change (or the end); SSE
  (over its last 0.5 s), RMSE, IAE, the normalized ISE of eq. (15) and the max control
  effort are measured over it, disturbances included — rejecting them is part of the job;
* the *transient window* is the flight window cut at the first disturbance (paper §4.3):
  rise time, settling time and overshoot describe the step response, not a gust.

Control efforts are the inputs the rotors actually produced: U1 = bΣΩ² (N) for altitude,
l·U2, l·U3 (N m) for roll and pitch, U4 (N m) for yaw (eqs. 8–11).

An axis whose reference equals its initial value has no step; its metrics are None.
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.core.control import AXES
from autopilot.core.metrics import step_metrics
from simlink.contract.airframe import NOMINAL, QuadrotorParams
from simlink.contract.scenario import Scenario
from simlink.simulator import RECORD_COLUMNS

_COL = {name: i for i, name in enumerate(RECORD_COLUMNS)}
METRIC_KEYS = ("rise_time_s", "settling_time_s", "overshoot_pct", "sse", "rmse", "iae", "ise",
               "max_effort")
EFFORT_UNITS = {"roll": "N m", "pitch": "N m", "yaw": "N m", "altitude": "N"}


def axis_signals(record: np.ndarray, airframe: QuadrotorParams = NOMINAL) -> dict[str, tuple]:
    """(response, effort) per axis from the truth record; altitude is up (−down)."""
    w1, w2, w3, w4 = (record[:, _COL[f"rotor{i}_rad_s"]] for i in range(1, 5))
    b, l, d = airframe.thrust_coeff_n_s2, airframe.arm_length_m, airframe.drag_coeff_nm_s2
    s1, s2, s3, s4 = w1 * w1, w2 * w2, w3 * w3, w4 * w4
    return {
        "roll": (record[:, _COL["roll_rad"]], l * b * (s4 - s2)),
        "pitch": (record[:, _COL["pitch_rad"]], l * b * (s1 - s3)),
        "yaw": (record[:, _COL["yaw_rad"]], d * (-s1 + s2 - s3 + s4)),
        "altitude": (-record[:, _COL["down_m"]], b * (s1 + s2 + s3 + s4)),
    }


def _reference(setpoint, axis: str) -> float:
    return {"roll": setpoint.roll_rad, "pitch": setpoint.pitch_rad, "yaw": setpoint.yaw_rad,
            "altitude": setpoint.altitude_m}[axis]


def _clean(value: float) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


def disturbance_starts(scenario: Scenario, end_s: float) -> list[tuple[float, float]]:
    """(start, duration) of every disturbance occurrence up to ``end_s`` (repeats expanded)."""
    starts = []
    for dist in scenario.disturbances:
        t = dist.t_s
        while t <= end_s:
            starts.append((t, dist.duration_s))
            if dist.repeat_s <= 0.0:
                break
            t += dist.repeat_s
    return sorted(starts)


def flight_windows(scenario: Scenario, end_s: float) -> tuple[float, float, float]:
    """(step time, transient end, flight-window end) for the scenario's first set-point."""
    first = scenario.setpoints[0]
    later = [sp.t_s for sp in scenario.setpoints[1:] if sp.t_s > first.t_s]
    window_end = min([end_s] + later)
    dists = [t for t, _ in disturbance_starts(scenario, window_end) if first.t_s < t < window_end]
    transient_end = min([window_end] + dists)
    return first.t_s, transient_end, window_end


def axis_metrics(record: np.ndarray, scenario: Scenario,
                 airframe: QuadrotorParams = NOMINAL) -> dict[str, dict[str, float | None] | None]:
    """Metrics per axis (see the module docstring for the windows)."""
    if len(record) < 2 or not scenario.setpoints:
        return {axis: None for axis in AXES}
    time_s = record[:, 0]
    t_step, t_transient, t_end = flight_windows(scenario, float(time_s[-1]) + scenario.dt_s)
    flight = (time_s >= t_step) & (time_s < t_end)
    transient = (time_s >= t_step) & (time_s < t_transient)
    setpoint = scenario.setpoints[0]
    out: dict[str, dict | None] = {}
    for axis, (response, effort) in axis_signals(record, airframe).items():
        reference = _reference(setpoint, axis)
        if setpoint.mode == "position" and axis in ("roll", "pitch"):
            out[axis] = None   # their set-points come from the position loop: no step
            continue
        start = int(np.argmax(time_s >= t_step))
        initial = float(response[start])
        if abs(reference - initial) < 1e-9 or flight.sum() < 2 or transient.sum() < 2:
            out[axis] = None
            continue
        whole = step_metrics(time_s[flight], response[flight], reference, step_time_s=t_step,
                             initial_value=initial, effort=effort[flight])
        step = step_metrics(time_s[transient], response[transient], reference,
                            step_time_s=t_step, initial_value=initial)
        values = whole.as_dict()
        for key in ("rise_time_s", "settling_time_s", "overshoot_pct"):
            values[key] = getattr(step, key)
        out[axis] = {key: _clean(values[key]) for key in METRIC_KEYS}
    return out


def markdown_table(axes: dict[str, dict | None], title: str = "") -> str:
    """Paper Table 3 layout (plus rise time and ISE), SI units, angles in rad."""
    lines = []
    if title:
        lines += [f"**{title}**", ""]
    lines.append("| Axis | SSE | RMSE | IAE | ISE (eq. 15) | Overshoot (%) | Rise time (s) "
                 "| Settling time (s) | Max control effort |")
    lines.append("|---|---|---|---|---|---|---|---|---|")
    labels = {"roll": "Roll φ (rad)", "pitch": "Pitch θ (rad)", "yaw": "Yaw ψ (rad)",
              "altitude": "Altitude z (m)"}

    def fmt(value, digits=4):
        return "—" if value is None else f"{value:.{digits}g}"

    for axis in AXES:
        m = axes.get(axis)
        if m is None:
            lines.append(f"| {labels[axis]} | — | — | — | — | — | — | — | — |")
            continue
        lines.append(
            f"| {labels[axis]} | {fmt(m['sse'], 3)} | {fmt(m['rmse'], 3)} | {fmt(m['iae'], 3)} "
            f"| {fmt(m['ise'], 3)} | {fmt(m['overshoot_pct'], 3)} | {fmt(m['rise_time_s'], 3)} "
            f"| {fmt(m['settling_time_s'], 3)} | {fmt(m['max_effort'], 3)} {EFFORT_UNITS[axis]} |")
    return "\n".join(lines)


def plot_responses(record: np.ndarray, scenario: Scenario, path, title: str = "") -> None:
    """PNG of the four responses against their references, and the control efforts."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    time_s = record[:, 0]
    signals = axis_signals(record)
    fig, axes = plt.subplots(4, 2, figsize=(11, 9), sharex=True)
    for row, axis in enumerate(AXES):
        response, effort = signals[axis]
        scale, unit = (1.0, "m") if axis == "altitude" else (180.0 / math.pi, "deg")
        refs = [scenario.setpoint_at(t) for t in time_s]
        ref = np.array([np.nan if sp is None else _reference(sp, axis) for sp in refs])
        axes[row, 0].plot(time_s, response * scale, label="response")
        if not (scenario.setpoints and scenario.setpoints[0].mode == "position"
                and axis in ("roll", "pitch")):
            axes[row, 0].plot(time_s, ref * scale, "--", label="reference")
        axes[row, 0].set_ylabel(f"{axis} ({unit})")
        axes[row, 1].plot(time_s, effort, color="tab:red")
        axes[row, 1].set_ylabel(f"effort ({EFFORT_UNITS[axis]})")
        for start, length in disturbance_starts(scenario, float(time_s[-1]) if len(time_s) else 0.0):
            for col in (0, 1):
                axes[row, col].axvspan(start, start + length, color="0.85")
    axes[0, 0].legend(loc="lower right")
    axes[-1, 0].set_xlabel("time (s)")
    axes[-1, 1].set_xlabel("time (s)")
    fig.suptitle(title or f"{scenario.name}: responses (left) and control efforts (right)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def smesc_table(smesc: dict) -> str:
    """Per axis: cost J of the first and best windows, and the gains before and after."""
    lines = ["| Axis | updates | J first | J best | J best / first | Kp, Ki, Kd initial "
             "| Kp, Ki, Kd tuned | reverts |",
             "|---|---|---|---|---|---|---|---|"]
    for axis in AXES:
        entry = smesc.get(axis)
        if entry is None:
            continue
        costs = [c for c in entry["cost_history"] if c is not None]
        first = costs[0] if costs else None
        best = entry.get("best_cost")
        ratio = f"{best / first:.2f}" if first and best else "—"
        fmt = lambda gains: ", ".join(f"{g:.4g}" for g in gains)   # noqa: E731
        lines.append(f"| {axis} | {len(costs)} | {first if first is None else f'{first:.3g}'} "
                     f"| {best if best is None else f'{best:.3g}'} | {ratio} "
                     f"| {fmt(entry['gains_initial'])} | {fmt(entry['gains_final'])} "
                     f"| {entry['reverts']} |")
    return "\n".join(lines)


def plot_smesc_costs(smesc: dict, path) -> None:
    """The paper's Fig. 5: the cost J of every measured window over time, per axis."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for axis in AXES:
        entry = smesc.get(axis)
        if entry and entry["cost_history"]:
            costs = [np.nan if c is None else c for c in entry["cost_history"]]
            ax.plot(entry["time_s"], costs, marker="o", label=axis)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("J (normalized ISE per window, eq. 15)")
    ax.set_title("SMESC: cost of each measured window")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _quaternions(roll, pitch, yaw) -> np.ndarray:
    """(N, 4) body-to-NED quaternions of ZYX Euler angles (:func:`simlink.contract.frames.euler_to_quaternion`)."""
    cr, sr = np.cos(0.5 * roll), np.sin(0.5 * roll)
    cp, sp = np.cos(0.5 * pitch), np.sin(0.5 * pitch)
    cy, sy = np.cos(0.5 * yaw), np.sin(0.5 * yaw)
    return np.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy], axis=1)


def estimator_metrics(record: np.ndarray, estimate: np.ndarray, estimate_columns: list[str]) -> dict:
    """The estimate the controllers flew on against the truth, at the same steps (docs/estimation.md):

    * ``attitude_rms_deg``: RMS of the angle of the rotation from the true attitude to the
      estimated one (tilt and heading together); ``tilt_rms_deg`` of the angle between the
      true and estimated body z axes; ``roll/pitch/yaw_rms_deg`` per Euler angle;
    * ``altitude_rms_m``: RMS of the altitude error; ``position_rms_m``: of the horizontal
      position error (north, east); ``velocity_rms_m_s``: of the 3-D velocity error.

    Rows are matched by time (µs); None when no step has both."""
    est_col = {name: i for i, name in enumerate(estimate_columns)}
    if len(record) == 0 or len(estimate) == 0:
        return {"attitude_rms_deg": None, "altitude_rms_m": None, "position_rms_m": None}
    truth_us = np.rint(record[:, _COL["t_s"]] * 1e6).astype(np.int64)
    est_us = np.rint(estimate[:, est_col["t_s"]] * 1e6).astype(np.int64)
    _, ti, ei = np.intersect1d(truth_us, est_us, return_indices=True)
    truth, est = record[ti], estimate[ei]

    def rms(x) -> float | None:
        return _clean(math.sqrt(float(np.mean(np.square(x))))) if len(x) else None

    euler = [(truth[:, _COL[f"{a}_rad"]], est[:, est_col[f"{a}_rad"]]) for a in ("roll", "pitch", "yaw")]
    qt = _quaternions(*(t for t, _ in euler))
    qe = _quaternions(*(e for _, e in euler))
    dot = np.clip(np.abs(np.sum(qt * qe, axis=1)), 0.0, 1.0)
    angle = 2.0 * np.arccos(dot)
    # body z axis in NED: the third column of R(q)
    def body_z(q):
        w, x, y, z = q.T
        return np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=1)
    tilt = np.arccos(np.clip(np.sum(body_z(qt) * body_z(qe), axis=1), -1.0, 1.0))
    yaw_err = (euler[2][1] - euler[2][0] + math.pi) % (2 * math.pi) - math.pi
    pos = np.stack([est[:, est_col[c]] - truth[:, _COL[c]] for c in ("north_m", "east_m")], axis=1)
    vel = np.stack([est[:, est_col[c]] - truth[:, _COL[c]] for c in ("vn_m_s", "ve_m_s", "vd_m_s")], axis=1)
    return {
        "attitude_rms_deg": _clean(math.degrees(rms(angle))),
        "tilt_rms_deg": _clean(math.degrees(rms(tilt))),
        "roll_rms_deg": _clean(math.degrees(rms(euler[0][1] - euler[0][0]))),
        "pitch_rms_deg": _clean(math.degrees(rms(euler[1][1] - euler[1][0]))),
        "yaw_rms_deg": _clean(math.degrees(rms(yaw_err))),
        "altitude_rms_m": rms(est[:, est_col["down_m"]] - truth[:, _COL["down_m"]]),
        "position_rms_m": rms(np.hypot(pos[:, 0], pos[:, 1])),
        "velocity_rms_m_s": rms(np.linalg.norm(vel, axis=1)),
        "steps": int(len(ti)),
    }
