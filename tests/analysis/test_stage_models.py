"""Stage models against central differences of the real stages (their compiled kernels
included) and against the poles they are designed to have."""

import numpy as np
import pytest

from drake_vrb.analysis.field_model import field_jacobians
from drake_vrb.analysis.stage_models import composer_jacobians, finite_difference_model
from drake_vrb.analysis.string_stability import lattice
from drake_vrb.fields.field_system import VectorFieldSystem
from drake_vrb.fields.fields import VectorFieldParams
from drake_vrb.math.layouts import JET_SIZE
from drake_vrb.operator_input.stick_filter import JoystickFilter
from drake_vrb.vrb.kinematics import VrbComposer


def test_stick_filter_model_is_its_exact_discretisation():
    """The filter is affine, so central differences give its matrix to round-off (~1e-10)."""
    period, tau = 1.0 / 128, 0.1
    system = JoystickFilter(period, tau)
    context = system.CreateDefaultContext()
    system.get_operator_command_input_port().FixValue(context, [0.1, -0.2, 0.3, 0.0])
    model = finite_difference_model("joystick_filter", system, context, period)
    decay = np.exp(-period / tau)
    for index in (0, 2, 5, 6):  # roll, pitch, yaw rate, throttle
        assert model.A[index, index] == pytest.approx(decay, abs=1e-9)
    assert model.A[4, 5] == pytest.approx(tau * (1 - decay), abs=1e-9)  # yaw from the filtered rate
    assert model.B["operator_command"][0, 0] == pytest.approx(1 - decay, abs=1e-9)


def test_composer_jacobians_match_the_compiled_stage():
    """Against central differences (step 1e-6) of the VrbComposer's output, computed by its
    compiled kernel, at a turning, tilted VRB with moving local jets: agreement to 1e-6 of the
    largest entry (differences' truncation and round-off are ~1e-9)."""
    rng = np.random.default_rng(3)
    n = 4
    vrb = rng.normal(scale=0.3, size=(2, JET_SIZE, 3))
    local = rng.normal(size=(n, JET_SIZE, 3))
    composer = VrbComposer(n)
    context = composer.CreateDefaultContext()

    def flat(v, r):
        composer.get_vrb_jet_input_port().FixValue(context, v.reshape(-1))
        composer.get_local_reference_input_port().FixValue(context, r.reshape(-1))
        return np.array(composer.get_flat_reference_output_port().Eval(context))

    d_local, d_vrb = composer_jacobians(vrb, local)
    h = 1e-6
    for jacobian, base, other in ((d_local, local, vrb), (d_vrb, vrb, local)):
        columns = []
        for j in range(base.size):
            step = np.zeros(base.size)
            step[j] = h
            plus, minus = (base.reshape(-1) + step).reshape(base.shape), (base.reshape(-1) - step).reshape(base.shape)
            if base is local:
                columns.append((flat(other, plus) - flat(other, minus)) / (2 * h))
            else:
                columns.append((flat(plus, other) - flat(minus, other)) / (2 * h))
        numeric = np.column_stack(columns)
        assert np.abs(jacobian.toarray() - numeric).max() < 1e-6 * np.abs(numeric).max()


def test_field_jacobians_recover_the_dense_jacobian():
    """The coloured (sparse) differences equal column-by-column differences of the stage's
    fields on a lattice packed inside V3's cut-off, with the flow and the smoothed reference
    apart (so each pair's one-sided magnitude is on one side of its corner): the colouring
    loses no dependence."""
    rng = np.random.default_rng(7)
    slots = lattice(3, 0.8)
    n = slots.shape[0]
    system = VectorFieldSystem(n, None, VectorFieldParams(), 1.0 / 128)
    z, e = rng.normal(scale=0.03, size=(n, 3)), rng.normal(scale=0.03, size=(n, 3))
    velocity = np.zeros((n, 3))
    vrb = np.zeros((2, JET_SIZE, 3))
    jacobians, _, colours = field_jacobians(system, slots, velocity, z, e, vrb)
    assert colours.max() + 1 > 1 and jacobians["z"].nnz > 3 * n
    h = 1e-6
    for name in ("z", "e", "position"):
        numeric = np.zeros((3 * n, 3 * n))
        for j in range(3 * n):
            args = {"z": z, "e": e, "position": slots}
            plus, minus = {k: v.copy() for k, v in args.items()}, {k: v.copy() for k, v in args.items()}
            plus[name].reshape(-1)[j] += h
            minus[name].reshape(-1)[j] -= h
            f = lambda a: system.fields(a["position"], a["z"], vrb, a["e"], velocity).reshape(-1)  # noqa: E731
            numeric[:, j] = (f(plus) - f(minus)) / (2 * h)
        assert np.abs(jacobians[name].toarray() - numeric).max() <= 1e-6 * max(np.abs(numeric).max(), 1.0)
