"""The fast plant kernels are generated from the readable plant, so a change to the plant is one edit.

``simlink.plant_codegen`` traces :func:`simlink.dynamics.state_derivative` (and RK4 around it)
into the simulator's ``ScalarRk4`` and the batch evaluator's ``FusedRk4``. The nominal kernels
are held to ``rk4_step`` in ``test_fast_paths.py`` and ``test_equivalence.py``; here a plant
*edited* in one place (a linear drag term the nominal plant does not have) gets kernels that
follow the edit bit for bit, and the tracer's rules are checked: same operation order, no
merging of 0.0 with -0.0, no branching on traced values.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from simlink import dynamics as dyn
from simlink import plant_codegen as gen
from simlink.contract.airframe import NOMINAL, QuadrotorParams
from simlink.dynamics import PlantConstants

DRAG_PER_S = 0.3
AIRFRAMES = (NOMINAL, QuadrotorParams(inertia_yy_kg_m2=8.1e-3, mass_kg=0.9),
             NOMINAL.with_variation(1.3, 0.7, (0.8, 1.0, 1.0, 0.9)))


def with_drag(state, rotor_cmd, const, wrench=(0.0, 0.0, 0.0, 0.0), xp=math):
    """The plant edited once: a linear drag on the three velocities."""
    derivative = list(dyn.state_derivative(state, rotor_cmd, const, wrench, xp))
    for i in (3, 4, 5):
        derivative[i] = derivative[i] - DRAG_PER_S * state[i]
    return derivative


def rk4_with_drag(state, rotor_cmd, const, dt_s, wrench, xp):
    return dyn._rk4_components(state, rotor_cmd, const, dt_s, wrench, xp, derivative=with_drag)


def _bits(values):
    return [struct.pack("<d", float(v)) for v in values]


def _random_states(rng, n):
    states = []
    for _ in range(n):
        s = list(rng.normal(0.0, 1.0, 16))
        s[6:9] = rng.uniform(-3.2, 3.2, 3)
        s[12:16] = rng.uniform(0.0, 400.0, 4)
        states.append([float(v) for v in s])
    return states


def test_an_edited_plant_gives_a_scalar_kernel_that_follows_the_edit_bit_for_bit():
    build = gen.compile_source(gen.scalar_rk4_source(rk4_with_drag, PlantConstants._fields,
                                                     dyn.STATE_NAMES), "test drag")["build"]
    rng = np.random.default_rng(5)
    for airframe in AIRFRAMES:
        const = PlantConstants.from_params(airframe)
        first_stage, step = build(const)
        nominal = dyn.ScalarRk4(const)
        for s in _random_states(rng, 40):
            cmd = tuple(float(v) for v in rng.uniform(0.0, 400.0, 4))
            wrench = tuple(float(v) for v in rng.normal(0.0, 0.2, 4))
            expected = rk4_with_drag(s, cmd, const, 1e-3, wrench, math)
            assert _bits(step(s, cmd, 1e-3, wrench)) == _bits(expected)
            assert _bits(step(s, cmd, 1e-3, wrench, first_stage(s, 1e-3, wrench))) == _bits(expected)
            # the edit reached the kernel: the nominal one differs where a velocity is non-zero
            assert _bits(nominal.step(s, cmd, 1e-3, wrench)[3:6]) != _bits(expected[3:6])


@pytest.mark.parametrize("with_wrench", [True, False])
def test_an_edited_plant_gives_a_batch_kernel_that_follows_the_edit_bit_for_bit(with_wrench):
    source, _scratch = gen.batch_derivative_source(with_drag, PlantConstants._fields, dyn.STATE_NAMES,
                                                   dyn.FUSED_ROWS, wrench=with_wrench)
    build = gen.compile_source(source, "test drag batch")["build"]
    n = 9
    airframes = [AIRFRAMES[i % 3] for i in range(n)]
    const = PlantConstants.stack(airframes)
    plant = dyn.FusedPlant(const, n)
    edited = build(plant)
    if with_wrench:
        plant.derivative = edited
    else:
        plant.derivative_free = edited
    rng = np.random.default_rng(8)
    full = np.array(_random_states(rng, n)).T
    rows = list(dyn.FUSED_ROWS)
    x = full[rows].copy()
    rk4, nominal = dyn.FusedRk4(x, 1e-3), dyn.FusedRk4(x.copy(), 1e-3)
    wrench = np.array([0.8, 0.1, -0.1, 0.02]) if with_wrench else None
    for _ in range(20):
        cmd = rng.uniform(0.0, 400.0, (4, n))
        full = np.stack(rk4_with_drag(full, tuple(cmd), const, 1e-3,
                                      tuple(wrench) if with_wrench else (0.0,) * 4, np))
        rk4.step(cmd, plant, wrench)
        nominal.step(cmd, dyn.FusedPlant(const, n), wrench)
        assert _bits(rk4.x.ravel()) == _bits(full[rows].ravel())
    # vz (fused row 4) feels the drag; the nominal kernel does not
    assert _bits(nominal.x[dyn.F_VZ]) != _bits(rk4.x[dyn.F_VZ])


def test_the_generated_code_keeps_the_operation_order():
    def left(state, *_):
        a, b, c = state[:3]
        return [(a + b) + c]

    def right(state, *_):
        a, b, c = state[:3]
        return [a + (b + c)]

    names = ("a", "b", "c") + tuple(f"u{i}" for i in range(13))
    values = [0.1, 0.2, 0.3] + [0.0] * 13
    got = []
    for f in (left, right):
        _fs, step = gen.compile_source(gen.scalar_rk4_source(f, (), names), "order")["build"](())
        got.append(step(values, (0.0,) * 4, 1e-3)[0])
    assert got == [(0.1 + 0.2) + 0.3, 0.1 + (0.2 + 0.3)]
    assert got[0] != got[1]          # the two orders round differently: the test can tell


def test_the_tracer_keeps_signed_zeros_apart_and_refuses_branches():
    g = gen.Graph()
    a = g.input("a", "state")
    assert (a * 0.0).index != (a * -0.0).index
    assert (a * 2.0).index == (a * 2.0).index            # the same operation, computed once
    assert (a + gen.ABSENT) is a                          # an absent input adds nothing
    with pytest.raises(TypeError):
        bool(a)                                           # `if traced:` cannot be traced
    with pytest.raises(TypeError):
        min(a, 0.0)                                       # nor a comparison
    with pytest.raises(TypeError):
        a + "text"


def test_the_simulator_runs_the_generated_kernel():
    # ScalarRk4 is built from the source dynamics publishes; what it runs is that code
    rk4 = dyn.ScalarRk4(PlantConstants.from_params(NOMINAL))
    assert rk4.step.__code__.co_filename == "<generated: simlink.dynamics.ScalarRk4>"
    assert "def step(state, rotor_cmd, dt_s" in dyn.SCALAR_RK4_SOURCE
