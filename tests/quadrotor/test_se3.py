"""SE(3) controller and rotor allocation: feed-forward consistency, error signs, clamping."""

import numpy as np
import pytest

from drake_vrb.math.rotations import rotation_and_body_rate
from drake_vrb.quadrotor.flatness import flat_to_reference, flat_to_state_and_input
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.quadrotor.plant import rotor_wrench
from drake_vrb.quadrotor.se3 import ControllerGains, allocate_rotors, se3_control

PARAMS = QuadrotorParams.drake_default()
FULL_INERTIA = QuadrotorParams(mass=1.3, arm_length=0.21,
                               inertia=((0.011, 0.0004, -0.0002), (0.0004, 0.013, 0.0003),
                                        (-0.0002, 0.0003, 0.021)),
                               force_constant=1.7, moment_constant=0.031, max_rotor_thrust=8.0)


def random_flat(n, seed):
    rng = np.random.default_rng(seed)
    flat = rng.normal(size=(n, 5, 4)) * np.array([1.0, 1.0, 2.0, 3.0, 5.0])[None, :, None]
    flat[:, 0, 2] += 1.0
    return flat


def hover_reference(n=1, yaw=0.0):
    flat = np.zeros((n, 5, 4))
    flat[:, 0, 2] = 1.0
    flat[:, 0, 3] = yaw
    return flat


def test_gains_validation():
    gains = ControllerGains(kp=2.0)
    assert gains.kp == [2.0, 2.0, 2.0]
    with pytest.raises(ValueError, match="ControllerGains.kv"):
        ControllerGains(kv=(1.0, -1.0, 1.0))
    with pytest.raises(ValueError, match="ControllerGains.kR"):
        ControllerGains(kR=(1.0, 2.0))
    with pytest.raises(ValueError, match="ControllerGains.kw"):
        ControllerGains(kw=np.nan)


@pytest.mark.parametrize("params", [PARAMS, QuadrotorParams.crazyflie()])
def test_zero_error_gives_exact_feed_forward(params):
    flat = random_flat(7, seed=1)
    state, rotors = flat_to_state_and_input(flat, params)
    ref = flat_to_reference(flat, params)
    wrench = se3_control(state, ref, params, ControllerGains())
    assert np.allclose(wrench[:, 0], ref.thrust, rtol=1e-12)
    scale = np.abs(ref.torque).max()
    assert np.allclose(wrench[:, 1:], ref.torque, rtol=0, atol=1e-10 * scale)
    assert np.allclose(rotor_wrench(rotors, params), wrench, rtol=1e-9, atol=1e-12 * scale)


def test_feedback_signs_restore_the_reference():
    ref = flat_to_reference(hover_reference(), PARAMS)
    state = np.zeros((1, 12))
    state[0, 2] = 1.0
    hover = se3_control(state, ref, PARAMS)
    assert np.allclose(hover, [[PARAMS.mass * PARAMS.gravity, 0, 0, 0]], atol=1e-12)
    def perturbed(index, value):
        out = state.copy()
        out[0, index] = value
        return out

    assert se3_control(perturbed(2, 0.9), ref, PARAMS)[0, 0] > hover[0, 0]  # below: more thrust
    assert se3_control(perturbed(3, 0.1), ref, PARAMS)[0, 1] < 0  # rolled right: negative roll torque
    assert se3_control(perturbed(5, 0.2), ref, PARAMS)[0, 3] < 0  # yaw error: negative yaw torque
    assert se3_control(perturbed(10, 1.0), ref, PARAMS)[0, 2] < 0  # pitch rate: damped
    # Offset in +x: command tilts the thrust towards -x (negative pitch torque after the
    # attitude error builds up -- here: pitch about +y with b3 towards -x means My < 0).
    assert se3_control(perturbed(0, 0.5), ref, PARAMS)[0, 2] < 0


def test_allocation_round_trip_and_clamping():
    rng = np.random.default_rng(2)
    u = rng.uniform(0.5, 4.0, size=(20, 4))
    wrench = rotor_wrench(u, PARAMS)
    back, clamped = allocate_rotors(wrench, PARAMS)
    assert np.allclose(back, u, rtol=1e-12) and not clamped.any()
    wild = wrench.copy()
    wild[3, 0] = 40.0           # beyond 4 * max_rotor_thrust
    wild[7, 1] = 5.0            # a roll torque no rotor pair can give with positive thrusts
    back, clamped = allocate_rotors(wild, PARAMS)
    assert clamped.tolist() == [i in (3, 7) for i in range(20)]
    assert back.min() >= 0.0 and back.max() <= PARAMS.max_rotor_thrust
    assert np.allclose(back[~clamped], u[~clamped])
    back, clamped = allocate_rotors(np.zeros((0, 4)), PARAMS)     # no quads (a swarm all failed)
    assert back.shape == (0, 4) and clamped.shape == (0,)


def matrix_form_se3_control(state, ref, params, gains):
    """Lee et al.'s law written quad-major with 3x3 matrices, one quad at a time: the
    reference the component-major se3_control is checked against."""
    kp, kv, kR, kw = (np.array(getattr(gains, k)) for k in ("kp", "kv", "kR", "kw"))
    J, m, g = params.inertia_matrix, params.mass, params.gravity
    Rs, ws = rotation_and_body_rate(state)
    out = []
    for i, (R, w) in enumerate(zip(Rs, ws)):
        A = m * (ref.acceleration[i] - kp * (state[i, :3] - ref.position[i])
                 - kv * (state[i, 6:9] - ref.velocity[i]) + [0.0, 0.0, g])
        b3 = A / np.linalg.norm(A)
        x_ref = ref.rotation[i][:, 0]
        yaw = np.arctan2(x_ref[1], x_ref[0])
        b1 = np.cross([-np.sin(yaw), np.cos(yaw), 0.0], b3)
        b1 /= np.linalg.norm(b1)
        Rc = np.column_stack([b1, np.cross(b3, b1), b3])
        E = Rc.T @ R - R.T @ Rc
        e_R = 0.5 * np.array([E[2, 1], E[0, 2], E[1, 0]])
        w_d, w_dot_d = R.T @ Rc @ ref.body_rate[i], R.T @ Rc @ ref.body_rate_dot[i]
        torque = (J @ (-kR * e_R - kw * (w - w_d)) + np.cross(w, J @ w)
                  - J @ (np.cross(w, w_d) - w_dot_d))
        out.append([A @ R[:, 2], *torque])
    return np.array(out)


@pytest.mark.parametrize("params", [PARAMS, QuadrotorParams.crazyflie(), FULL_INERTIA],
                         ids=["drake_default", "crazyflie", "full_inertia"])
def test_component_major_control_equals_matrix_form(params):
    rng = np.random.default_rng(3)
    flat = random_flat(40, seed=4)
    state, _ = flat_to_state_and_input(flat, params)
    state = state + rng.normal(size=state.shape) * np.r_[[0.3] * 3, [0.2] * 3, [0.5] * 3, [1.0] * 3]
    ref = flat_to_reference(flat, params)
    ours = se3_control(state, ref, params, ControllerGains())
    theirs = matrix_form_se3_control(state, ref, params, ControllerGains())
    assert np.abs(ours[:, 1:]).max() > 1e-3 * np.abs(ours[:, 0]).max()  # real torques
    assert np.allclose(ours, theirs, rtol=1e-12, atol=1e-12 * np.abs(theirs).max(axis=0))
