"""One source per algorithm, three ways to run it: reference × scalar × batch.

Each algorithm with a fast path has a readable reference in the library next to it
(:func:`autopilot.core.pid.reference_pid_step`, :func:`autopilot.core.mixer.reference_mix`,
:class:`autopilot.core.control.ReferenceController`, :func:`simlink.dynamics.rk4_step` with
``xp=math`` and :func:`simlink.dynamics.apply_ground_contact`), a scalar version that the
flight stack and the simulator run every step (``Pid``, ``QuadMixer``, ``FlightController``,
``ScalarRk4``) and a batch version that :mod:`autopilot.tuning.batch_eval` runs on N vehicles
at once (``BatchPid``, ``BatchMixer``, ``BatchCascade``, ``FusedRk4``; for the plant also the
generic ``rk4_step(xp=numpy)``). Here each version flies the same N independent input
sequences and must give the reference's values exactly (``==`` element by element, NaN equal
to NaN; the batch altitude loop runs in the down frame, where a zero may change sign).

Every check is also run against an implementation with one parameter nudged by 1e-9
relative (``test_the_check_can_fail``): a comparison that cannot tell those apart would pass
for the wrong reason. The position-mode reference is the library's own position loop
(``ReferenceController``), not the production ``_position_loop`` / ``Pid.update``.

The batch versions use numpy's sin/cos where the references use libm's (``math``); on the
platforms this runs on they agree bit for bit (the tests would say otherwise).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from autopilot.core.control import (
    BatchCascade,
    ControllerGains,
    FlightController,
    FlightSetpoint,
    ReferenceController,
    VehicleEstimate,
)
from autopilot.core.mixer import BatchMixer, MixerScales, QuadMixer, reference_mix
from autopilot.core.pid import BatchPid, Pid, PidGains, reference_pid_step
from params.schema import ParamSchema
from params.store import ParamStore
from simlink import dynamics
from simlink.contract.airframe import NOMINAL, QuadrotorParams
from simlink.dynamics import PlantConstants

N = 16                  # independent sequences (the batch's columns)
NUDGE = 1.0 + 1e-9      # the mutation of test_the_check_can_fail
SPECIALS = (math.nan, -0.0, 0.0, 1.0, -1.0, 3.0, -3.0, 1e6)
AIRFRAMES = (NOMINAL, QuadrotorParams(inertia_yy_kg_m2=8.1e-3, mass_kg=0.9),
             NOMINAL.with_variation(1.3, 0.7, (0.8, 1.0, 1.0, 0.9)))
_DEFAULTS = ControllerGains.from_params(ParamStore(ParamSchema.load()).values())
# the defaults with an integral term in the position loop (POS_KI is 0 by default, which
# would leave the position loop's dt and integrator unchecked)
GAINS = replace(_DEFAULTS, position=replace(_DEFAULTS.position, ki=0.05))


def _draw(rng, shape, scale, specials=0.03):
    """Normal values with a few specials (±0, ±1, ±3, huge) mixed in, and NaN in the last two
    columns only (a NaN stays in an integrator for good: the other columns stay finite)."""
    values = rng.normal(0.0, scale, shape)
    pick = rng.random(shape) < specials
    values[pick] = rng.choice(SPECIALS, int(pick.sum()))
    if np.ndim(values) == 2:
        finite = values[:, :-2]
        finite[np.isnan(finite)] = 0.0
    else:
        values[np.isnan(values)] = 0.0
    return values


# --------------------------------------------------------------------------- PID
def pid_case(impl: str, mutate: bool = False, steps: int = 300) -> np.ndarray:
    """(steps, 3, N): output, integrator, saturated of N loops fed random errors and rates."""
    rng = np.random.default_rng(11)
    kp, ki, kd = rng.uniform(0.0, 5.0, (3, N))
    limit = rng.uniform(0.05, 3.0, N)
    measurement, setpoint = _draw(rng, (steps, N), 1.0), _draw(rng, (steps, N), 1.0)
    rate = _draw(rng, (steps, N), 3.0)
    flags = rng.random((steps, N)) < 0.2
    dts = rng.uniform(1e-4, 0.05, steps)
    if mutate:
        kp = kp * NUDGE
    out = np.empty((steps, 3, N))
    if impl == "batch":
        pid = BatchPid(kp, ki, kd, limit)
        for k in range(steps):
            out[k, 0] = pid.update(measurement[k], setpoint[k], float(dts[k]), rate[k], flags[k])
            out[k, 1], out[k, 2] = pid.integrator, pid.saturated
        return out
    for i in range(N):
        gains, lim = PidGains(kp[i], ki[i], kd[i]), float(limit[i])
        pid, integrator = Pid(gains, lim), 0.0
        for k in range(steps):
            m, s, r, f, dt = (float(measurement[k, i]), float(setpoint[k, i]), float(rate[k, i]),
                              bool(flags[k, i]), float(dts[k]))
            if impl == "scalar":
                out[k, :, i] = (pid.update(m, s, dt, r, f), pid.integrator, pid.status.saturated)
            else:
                output, integrator, saturated = reference_pid_step(gains, lim, lim, integrator,
                                                                   s - m, r, dt, f)
                out[k, :, i] = (output, integrator, saturated)
    return out


# --------------------------------------------------------------------------- mixer
def mixer_case(impl: str, mutate: bool = False, steps: int = 200) -> np.ndarray:
    """(steps, 8, N): four motors and four flags, demands through every saturation branch."""
    rng = np.random.default_rng(12)
    airframe = replace(NOMINAL, arm_length_m=NOMINAL.arm_length_m * NUDGE) if mutate else NOMINAL
    scale = rng.choice([1.0, 0.1, 0.01], (steps, N))   # small, unsaturated demands too
    thrust = rng.uniform(-5.0, 30.0, (steps, N))
    roll, pitch = _draw(rng, (steps, N), 1.5) * scale, _draw(rng, (steps, N), 1.5) * scale
    yaw = _draw(rng, (steps, N), 0.3) * scale
    out = np.empty((steps, 8, N))
    if impl == "batch":
        mixer = BatchMixer(airframe, (N,))
        for k in range(steps):
            out[k, 0:4] = mixer.mix(thrust[k], np.stack((roll[k], pitch[k])), yaw[k])
            out[k, 4:8] = (mixer.roll_pitch_limited, mixer.yaw_limited,
                           mixer.thrust_limited_high, mixer.thrust_limited_low)
        return out
    quad, scales = QuadMixer(airframe), MixerScales.for_airframe(airframe)
    for k in range(steps):
        for i in range(N):
            demand = (float(thrust[k, i]), float(roll[k, i]), float(pitch[k, i]), float(yaw[k, i]))
            if impl == "scalar":
                motors, status = quad.mix(*demand), quad.status
            else:
                motors, status = reference_mix(scales, *demand)
            out[k, :, i] = motors + tuple(status)
    return out


# --------------------------------------------------------------------------- plant
def plant_case(impl: str, mutate: bool = False, steps: int = 150) -> np.ndarray:
    """(steps, 12, N): the fused rows of N vehicles (three airframes) stepped by RK4 with
    the ground contact after each step; some start just above the ground, falling."""
    rng = np.random.default_rng(13)
    dt = 1e-3
    airframes = [AIRFRAMES[i % len(AIRFRAMES)] for i in range(N)]
    if mutate:
        airframes[0] = replace(airframes[0], mass_kg=airframes[0].mass_kg * NUDGE)
    consts = [PlantConstants.from_params(a) for a in airframes]
    state = np.zeros((dynamics.STATE_SIZE, N))
    state[0:2] = rng.normal(0.0, 1.0, (2, N))
    state[2] = -rng.uniform(0.0, 0.05, N)                   # down: 0 to 5 cm above the ground
    state[3:6] = rng.normal(0.0, 0.5, (3, N))
    state[6:9] = rng.normal(0.0, 0.3, (3, N))
    state[9:12] = rng.normal(0.0, 1.0, (3, N))
    state[12:16] = rng.uniform(250.0, 330.0, (4, N))
    commands = rng.uniform(200.0, 396.0, (steps, 4, N))
    wrenches = [(0.8, 0.1, -0.1, 0.02) if 50 <= k < 70 else None for k in range(steps)]
    rows = list(dynamics.FUSED_ROWS)
    out = np.empty((steps, 12, N))
    if impl in ("batch", "xp"):
        plant = dynamics.FusedPlant(PlantConstants.stack(airframes), N)
        x = state[rows].copy() if impl == "batch" else state.copy()
        rk4 = dynamics.FusedRk4(x, dt)
        for k in range(steps):
            w = wrenches[k]
            if impl == "batch":
                rk4.step(commands[k], plant, None if w is None else np.array(w))
                dynamics.apply_ground_contact_batch(x, dynamics.FUSED_ROWS)
                out[k] = x
            else:
                x = dynamics.rk4_step(x, tuple(commands[k]), plant.const, dt,
                                      (0.0,) * 4 if w is None else w, xp=np)
                dynamics.apply_ground_contact_batch(x)
                out[k] = x[rows]
        return out
    for i in range(N):
        s = [float(v) for v in state[:, i]]
        scalar = dynamics.ScalarRk4(consts[i])
        for k in range(steps):
            cmd, w = tuple(float(v) for v in commands[k, :, i]), wrenches[k] or (0.0,) * 4
            if impl == "scalar":
                s = scalar.step(s, cmd, dt, w)
            else:
                s = dynamics.rk4_step(s, cmd, consts[i], dt, w)
            dynamics.apply_ground_contact(s)
            out[k, :, i] = [s[j] for j in rows]
    return out


# --------------------------------------------------------------------------- cascade
def _estimates(rng, steps):
    """Random estimates (NED, FRD) with specials: (steps, N) arrays by field."""
    return {"north": _draw(rng, (steps, N), 2.0), "east": _draw(rng, (steps, N), 2.0),
            "down": -np.abs(_draw(rng, (steps, N), 5.0)), "vn": _draw(rng, (steps, N), 1.0),
            "ve": _draw(rng, (steps, N), 1.0), "vd": _draw(rng, (steps, N), 1.0),
            "roll": _draw(rng, (steps, N), 0.3), "pitch": _draw(rng, (steps, N), 0.3),
            "yaw": _draw(rng, (steps, N), 2.0), "droll": _draw(rng, (steps, N), 1.0),
            "dpitch": _draw(rng, (steps, N), 1.0), "dyaw": _draw(rng, (steps, N), 1.0)}


def _estimate(e, k, i, t_us):
    v = {name: float(a[k, i]) for name, a in e.items()}
    return VehicleEstimate(t_us, (v["north"], v["east"], v["down"]), (v["vn"], v["ve"], v["vd"]),
                           (v["roll"], v["pitch"], v["yaw"]), (v["droll"], v["dpitch"], v["dyaw"]))


def _scalar_run(impl, gains, estimates, setpoint_at, times_us, dts, steps):
    """(steps, 23, N): motors, thrust, torques, attitude set-points, then the integrators and
    the saturation flags of the six loops (roll, pitch, yaw, altitude, north, east), from
    the scalar or the reference cascade."""
    out = np.empty((steps, 23, N))
    for i in range(N):
        ctl = (FlightController if impl == "scalar" else ReferenceController)(gains, NOMINAL)
        for k in range(steps):
            o = ctl.update(_estimate(estimates, k, i, int(times_us[k])), setpoint_at(k, i), dts[k])
            if impl == "scalar":
                integrators = tuple(p.integrator for p in ctl.pids())
                saturated = tuple(float(p.status.saturated) for p in ctl.pids())
            else:
                integrators = tuple(ctl.integrators[n] for n in ReferenceController.LOOPS)
                saturated = tuple(float(ctl.saturated[n]) for n in ReferenceController.LOOPS)
            out[k, :, i] = (o.motors + (o.thrust_n,) + o.torque_frd_nm + o.attitude_setpoint_rad
                            + integrators + saturated)
    return out


def cascade_attitude_case(impl: str, mutate: bool = False, steps: int = 300) -> np.ndarray:
    """(steps, 8, N): motors and the four attitude/altitude integrators, attitude mode with a
    new set-point every 100 steps (the batch's feature set: no thrust or rate feed-forward)."""
    rng = np.random.default_rng(14)
    gains = replace(GAINS, roll=replace(GAINS.roll, kp=GAINS.roll.kp * NUDGE)) if mutate else GAINS
    est = _estimates(rng, steps)
    sps = [[FlightSetpoint("attitude", *(float(v) for v in _draw(rng, 3, 0.5)),
                           abs(float(_draw(rng, 1, 5.0)[0])))
            for _ in range(N)] for _ in range(steps // 100 + 1)]
    dts = [2e-3 if k == 0 else 1e-3 for k in range(steps)]
    times = np.arange(steps) * 1000
    if impl != "batch":
        full = _scalar_run(impl, gains, est, lambda k, i: sps[k // 100][i], times, dts, steps)
        return np.concatenate([full[:, 0:4], full[:, 11:15]], axis=1)
    kp, ki, kd = (np.array([[getattr(getattr(gains, axis), c)] * N for axis in
                            ("altitude", "roll", "pitch", "yaw")]) for c in ("kp", "ki", "kd"))
    cascade = BatchCascade(kp, ki, kd, NOMINAL, gains.altitude_acc_max_m_s2,
                           gains.tilt_max_rad, N)
    out = np.empty((steps, 8, N))
    for k in range(steps):
        if k % 100 == 0:
            rows = [cascade.setpoint(sp.altitude_m, sp.roll_rad, sp.pitch_rad, sp.yaw_rad)[:, 0]
                    for sp in sps[k // 100]]
            setpoint = np.ascontiguousarray(np.stack(rows, axis=1))
        measured = np.stack([est["down"][k], est["roll"][k], est["pitch"][k], est["yaw"][k]])
        rates = np.stack([est["vd"][k], est["droll"][k], est["dpitch"][k], est["dyaw"][k]])
        out[k, 0:4] = cascade.update(measured, rates, np.cos(measured[1:3]), setpoint, dts[k])
        integ = cascade.pid.integrator                     # rows: altitude (down), roll, pitch, yaw
        out[k, 4:8] = integ[1], integ[2], integ[3], -integ[0]
    return out


def cascade_position_case(impl: str, mutate: bool = False, steps: int = 1500) -> np.ndarray:
    """(steps, 23, N): the whole ControlOutput and the six loops' state, the modes alternating
    every 300 steps, with thrust overrides, velocity feed-forward and a jittered clock (the
    50 Hz position loop then runs with other periods than 20 ms)."""
    rng = np.random.default_rng(15)
    gains = GAINS
    if mutate:
        gains = replace(GAINS, position=replace(GAINS.position, kp=GAINS.position.kp * NUDGE))
    est = _estimates(rng, steps)
    times = np.cumsum(rng.choice([1000, 1000, 1000, 700, 4000], steps))
    dts = [1e-3] * steps
    sp_table = {}

    def setpoint_at(k, i):
        key = (k // 50, i)
        if key not in sp_table:
            mode = "position" if (k // 300) % 2 == 0 else "attitude"
            thrust = None if rng.random() < 0.8 else abs(float(_draw(rng, 1, 10.0)[0]))
            ff = (0.0,) * 4 if rng.random() < 0.6 else tuple(float(v) for v in _draw(rng, 4, 1.0))
            d = [float(v) for v in _draw(rng, 6, 1.0)]
            sp_table[key] = FlightSetpoint(mode, 0.5 * d[0], 0.5 * d[1], 2.0 * d[2], abs(5.0 * d[3]),
                                           3.0 * d[4], 3.0 * d[5], thrust, *ff)
        return sp_table[key]

    # the set-points are drawn in (k, i) order whatever the implementation
    for k in range(steps):
        for i in range(N):
            setpoint_at(k, i)
    return _scalar_run(impl, gains, est, setpoint_at, times, dts, steps)


CASES = {"pid": (pid_case, ("scalar", "batch")),
         "mixer": (mixer_case, ("scalar", "batch")),
         "plant": (plant_case, ("scalar", "batch", "xp")),
         "cascade-attitude": (cascade_attitude_case, ("scalar", "batch")),
         "cascade-position": (cascade_position_case, ("scalar",))}
BATCH = ("batch", "xp")
PAIRS = [(name, impl) for name, (_, impls) in CASES.items() for impl in impls]


def _agree(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and bool(np.array_equal(a, b, equal_nan=True))


@pytest.fixture(scope="module")
def references():
    return {}


def _reference(references, name):
    if name not in references:
        references[name] = CASES[name][0]("reference")
    return references[name]


@pytest.mark.parametrize(("algorithm", "impl"), PAIRS)
def test_fast_path_equals_the_reference(references, algorithm, impl):
    expected = _reference(references, algorithm)
    got = CASES[algorithm][0](impl)
    if impl in BATCH:     # NaN semantics are the scalar code's only (a NaN vehicle is parked)
        expected, got = expected[..., :-2], got[..., :-2]
    assert np.isfinite(expected).mean() > 0.8           # mostly ordinary values
    mismatch = ~((got == expected) | (np.isnan(got) & np.isnan(expected)))
    assert not mismatch.any(), f"first mismatch at (step, output, column) {np.argwhere(mismatch)[0]}"


@pytest.mark.parametrize(("algorithm", "impl"), PAIRS)
def test_the_check_can_fail(references, algorithm, impl):
    """The same comparison against an implementation with one gain/parameter nudged by
    1e-9 relative must fail: the check above can tell a wrong implementation."""
    expected, got = _reference(references, algorithm), CASES[algorithm][0](impl, mutate=True)
    if impl in BATCH:
        expected, got = expected[..., :-2], got[..., :-2]
    assert not _agree(got, expected)
