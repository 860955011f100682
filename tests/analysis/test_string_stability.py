"""Packed formations: the linear spread of a flow disturbance against the nonlinear field flow,
and the buckling the linearization predicts, seen in the nonlinear flow."""

import numpy as np

from drake_vrb.analysis.field_model import chain_matrices
from drake_vrb.analysis.string_stability import flow_step, line, packed_model, rest_state, spread
from drake_vrb.fields.field_system import VectorFieldSystem
from drake_vrb.fields.fields import VectorFieldParams

PERIOD = 1.0 / 128


def test_a_pulse_spreads_as_predicted():
    """A 1 cm/s pulse on quad 0's flow for one step, at the rest of a line of 4 packed at 0.85 m:
    every quad's deformation follows the linear model within 2 % of the peak (the deviations
    are ~1e-4 m, so the field's curvature contributes ~1e-4 of the peak)."""
    slots = line(4, 0.85)
    system = VectorFieldSystem(4, None, VectorFieldParams(), PERIOD)
    chain, _ = rest_state(system, slots)
    A, Gamma, pick_e, _ = packed_model(system, slots, chain)
    pulse = np.zeros((4, 3))
    pulse[0] = [0.01, 0.004, 0.0]
    steps = 400
    flown, x = [], chain.copy()
    linear, dx = [], Gamma @ pulse.reshape(-1)
    matrices = chain_matrices(system)
    x = flow_step(system, x, slots, pulse, matrices)
    for _ in range(steps):
        flown.append((x - chain)[:, 1].copy())
        linear.append((pick_e @ dx).reshape(4, 3))
        x = flow_step(system, x, slots, matrices=matrices)
        dx = A @ dx
    flown, linear = np.array(flown), np.array(linear)
    assert np.abs(flown[:, 1:]).max() > 0.05 * np.abs(flown[:, 0]).max()  # the neighbours do move
    assert np.abs(flown - linear).max() < 0.02 * np.abs(flown).max()
    result = spread(system, slots)
    assert result["stable"] and 0 < result["gains"][1] < result["gains"][0]


def test_a_long_packed_line_buckles():
    """Eight quads packed at 0.8 m: the rest the symmetric start reaches has an eigenvalue
    outside the unit circle, and a 0.1 mm zigzag grows in the nonlinear flow (by more than 10x in
    20 s), while in a line of 4 it dies out."""
    for n, grows in ((8, True), (4, False)):
        slots = line(n, 0.8)
        system = VectorFieldSystem(n, None, VectorFieldParams(), PERIOD)
        result = spread(system, slots, period_limit=False)
        assert result["stable"] is (not grows)
        chain, _ = rest_state(system, slots)
        x = chain.copy()
        x[:, 0, 1] += 1e-4 * (-1.0) ** np.arange(n)  # zigzag across the line
        matrices = chain_matrices(system)
        for _ in range(int(20.0 / PERIOD)):
            x = flow_step(system, x, slots, matrices=matrices)
        growth = np.abs(x[:, 1, 1]).max() / 1e-4
        assert (growth > 10.0) if grows else (growth < 1.0), (n, growth)
