"""Tests of drake_vrb.vrb: rotation jets and Prop. 1/2 composition against finite differences."""

import numpy as np
import pytest
from pydrake.math import RollPitchYaw

from drake_vrb.vrb import kinematics as vrb

# Analytic inputs: each component is A sin(w t + phi), whose k-th derivative is
# A w^k sin(w t + phi + k pi / 2) -- exact jets for any t.
VRB_POSITION = (np.array([1.0, -0.7, 0.4]), np.array([0.9, 1.3, 2.1]), np.array([0.3, 1.1, -0.5]))
VRB_EULER = (np.array([0.4, 0.3, 1.7]), np.array([1.7, 1.1, 0.6]), np.array([0.2, -0.4, 0.9]))
NUM_QUADS = 4
RNG = np.random.default_rng(7)
LOCAL = (RNG.uniform(0.2, 1.5, (NUM_QUADS, 3)), RNG.uniform(0.5, 2.5, (NUM_QUADS, 3)),
         RNG.uniform(-np.pi, np.pi, (NUM_QUADS, 3)))
LOCAL_OFFSET = RNG.uniform(-2.0, 2.0, (NUM_QUADS, 3))


def sinusoid_jet(amplitude, omega, phase, t, offset=0.0):
    """``(..., 5, d)`` jet of ``offset + A sin(w t + phi)`` (component-wise)."""
    k = np.arange(5)[:, None]
    out = amplitude[..., None, :] * omega[..., None, :] ** k * np.sin(
        omega[..., None, :] * t + phase[..., None, :] + k * np.pi / 2)
    out[..., 0, :] += offset
    return out


def vrb_at(t):
    return np.stack([sinusoid_jet(*VRB_POSITION, t), sinusoid_jet(*VRB_EULER, t)])


def local_at(t):
    return sinusoid_jet(*LOCAL, t, offset=LOCAL_OFFSET)


def central_difference(f, t, h):
    return (f(t + h) - f(t - h)) / (2 * h)


@pytest.mark.parametrize("t", [0.0, 0.37, 1.9])
def test_rotation_jet_value_matches_drake_and_is_orthogonal(t):
    euler = vrb_at(t)[1]
    rotation = vrb.euler_zyx_rotation_jet(euler)
    assert rotation.shape == (5, 3, 3)
    np.testing.assert_allclose(rotation[0], RollPitchYaw(euler[0]).ToRotationMatrix().matrix(), atol=1e-14)
    np.testing.assert_allclose(rotation[0] @ rotation[0].T, np.eye(3), atol=1e-14)
    # Derivative of R R^T = I: R' R^T + R R'^T = 0 (R^T R' is skew).
    skew = rotation[0].T @ rotation[1]
    np.testing.assert_allclose(skew, -skew.T, atol=1e-12)


@pytest.mark.parametrize("t", [0.0, 0.37, 1.9])
def test_rotation_jet_derivatives_match_finite_differences(t):
    h = 1e-5
    jet = vrb.euler_zyx_rotation_jet(vrb_at(t)[1])
    for k in range(1, 5):
        numeric = central_difference(lambda s: vrb.euler_zyx_rotation_jet(vrb_at(s)[1])[k - 1], t, h)
        scale = max(1.0, np.abs(jet[k]).max())
        np.testing.assert_allclose(numeric, jet[k], atol=1e-6 * scale, err_msg=f"order {k}")


@pytest.mark.parametrize("t", [0.0, 0.37, 1.9])
def test_prop2_composition_matches_finite_differences(t):
    # Rolling, pitching, yawing, translating VRB with time-varying local positions.
    h = 1e-5
    world = vrb.compose_world_positions(vrb_at(t), local_at(t))
    assert world.shape == (NUM_QUADS, 5, 3)
    # Order 0 from an independent rotation: p = p_v + R_v r with Drake's RollPitchYaw.
    rotation = RollPitchYaw(vrb_at(t)[1, 0]).ToRotationMatrix().matrix()
    np.testing.assert_allclose(world[:, 0], vrb_at(t)[0, 0] + local_at(t)[:, 0] @ rotation.T, atol=1e-13)
    for k in range(1, 5):
        numeric = central_difference(lambda s: vrb.compose_world_positions(vrb_at(s), local_at(s))[:, k - 1],
                                     t, h)
        scale = max(1.0, np.abs(world[:, k]).max())
        np.testing.assert_allclose(numeric, world[:, k], atol=1e-6 * scale, err_msg=f"order {k}")


def test_prop2_reduces_to_prop1_for_constant_local_positions():
    vrb_jet = vrb_at(0.8)
    local = np.zeros((NUM_QUADS, 5, 3))
    local[:, 0] = LOCAL_OFFSET
    world = vrb.compose_world_positions(vrb_jet, local)
    rotation = vrb.euler_zyx_rotation_jet(vrb_jet[1])
    for k in range(5):  # Prop. 1: p^(k) = p_v^(k) + R_v^(k) r
        np.testing.assert_allclose(world[:, k], vrb_jet[0, k] + LOCAL_OFFSET @ rotation[k].T, atol=1e-12)


def test_flat_outputs_yaw_default_and_explicit():
    vrb_jet, local = vrb_at(0.3), local_at(0.3)
    flat = vrb.flat_outputs(vrb_jet, local)
    assert flat.shape == (NUM_QUADS, 5, 4)
    np.testing.assert_array_equal(flat[:, :, :3], vrb.compose_world_positions(vrb_jet, local))
    np.testing.assert_array_equal(flat[:, :, 3], np.broadcast_to(vrb_jet[1, :, 2], (NUM_QUADS, 5)))
    yaw = RNG.normal(size=(NUM_QUADS, 5))
    np.testing.assert_array_equal(vrb.flat_outputs(vrb_jet, local, yaw)[:, :, 3], yaw)


def test_vrb_jet_helper():
    jet = vrb.vrb_jet(position=(1, 2, 3), euler=(0.1, 0.2, 0.3))
    assert jet.shape == (2, 5, 3)
    np.testing.assert_array_equal(jet[0, 0], [1, 2, 3])
    np.testing.assert_array_equal(jet[1, 0], [0.1, 0.2, 0.3])
    assert not jet[:, 1:].any()
    local = np.zeros((2, 5, 3))
    local[:, 0] = [[1, 0, 0], [0, 1, 0]]
    # Yaw 0.3 only contributes through Rz: check one composed point.
    world = vrb.compose_world_positions(vrb.vrb_jet((1, 2, 3), (0, 0, 0.3)), local)
    np.testing.assert_allclose(world[0, 0], [1 + np.cos(0.3), 2 + np.sin(0.3), 3], atol=1e-15)
    assert not world[:, 1:].any()


def test_vrb_composer_matches_pure_function(kernels):
    """numpy path: bit for bit, on any CPU -- the system calls the very function it is compared
    with (one BLAS product of the same arrays, the operator built by the same code). The
    compiled kernel sums the 15 Leibniz products in another order: a few ulp of |p| ~ 10."""
    def assert_same(actual, desired):
        if kernels:
            np.testing.assert_allclose(actual, desired, rtol=1e-13, atol=1e-13)
        else:
            np.testing.assert_array_equal(actual, desired)

    n = 7
    rng = np.random.default_rng(3)
    vrb_jet, local = rng.normal(size=(2, 5, 3)), rng.normal(size=(n, 5, 3))
    system = vrb.VrbComposer(n)
    assert system.GetInputPort("vrb_jet").size() == 30
    assert system.GetInputPort("local_reference").size() == 15 * n
    assert system.GetOutputPort("flat_reference").size() == 20 * n
    context = system.CreateDefaultContext()
    system.GetInputPort("vrb_jet").FixValue(context, vrb_jet.reshape(-1))
    system.GetInputPort("local_reference").FixValue(context, local.reshape(-1))
    out = system.GetOutputPort("flat_reference").Eval(context)
    assert_same(out, vrb.flat_outputs(vrb_jet, local).reshape(-1))
    # Direct feedthrough from both inputs (a new input changes the output at once).
    system.GetInputPort("vrb_jet").FixValue(context, 2 * vrb_jet.reshape(-1))
    out2 = system.GetOutputPort("flat_reference").Eval(context)
    assert_same(out2, vrb.flat_outputs(2 * vrb_jet, local).reshape(-1))
    # The cached Prop. 2 operator follows the attitude jet: a new position with the same
    # attitude, then the first jet again.
    moved = 2 * vrb_jet
    moved[0] += 1.0
    for jet in (moved, vrb_jet):
        system.GetInputPort("vrb_jet").FixValue(context, jet.reshape(-1))
        assert_same(system.GetOutputPort("flat_reference").Eval(context),
                                      vrb.flat_outputs(jet, local).reshape(-1))


@pytest.mark.parametrize("call, name", [
    (lambda: vrb.euler_zyx_rotation_jet(np.zeros((4, 3))), "euler"),
    (lambda: vrb.compose_world_positions(np.zeros((5, 3)), np.zeros((1, 5, 3))), "vrb"),
    (lambda: vrb.compose_world_positions(np.zeros((2, 5, 3)), np.zeros((1, 3))), "local"),
    (lambda: vrb.compose_world_positions(np.full((2, 5, 3), np.nan), np.zeros((1, 5, 3))), "vrb"),
    (lambda: vrb.flat_outputs(np.zeros((2, 5, 3)), np.zeros((3, 5, 3)), np.zeros((2, 5))), "yaw"),
    (lambda: vrb.vrb_jet(position=(0, 0)), "position"),
    (lambda: vrb.VrbComposer(0), "num_quads"),
])
def test_bad_input_errors_name_the_argument(call, name):
    with pytest.raises(ValueError, match=name):
        call()
