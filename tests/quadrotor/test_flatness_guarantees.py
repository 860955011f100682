"""Flat outputs -> Drake states: the Euler angles returned realise the flatness attitude for
every attitude, the quad upside down included, and the yaw is the commanded one, unwrapped."""

import numpy as np
from pydrake.math import RollPitchYaw, RotationMatrix

from drake_vrb.quadrotor.flatness import flat_to_reference, flat_to_state_and_input
from drake_vrb.quadrotor.params import QuadrotorParams


def test_states_realise_the_attitude_upright_and_upside_down_with_the_yaw_unwrapped():
    """Accelerations below -g turn the body z axis downwards (the quad flies inverted): the
    ZYX angles of the state must still give the flatness rotation (Drake's RollPitchYaw), and
    where the quad is upright the state's yaw is the commanded yaw itself, however many turns."""
    params = QuadrotorParams()
    rng = np.random.default_rng(7)
    flat = rng.normal(size=(40, 5, 4))
    flat[:, 0, 3] = rng.uniform(-12.0, 12.0, 40)            # yaw: several turns either way
    flat[:20, 2, 2] = -2.5 * params.gravity + rng.normal(size=20)   # inverted
    flat[20:, 2, 2] = rng.uniform(-0.5, 5.0, 20)                    # upright
    state, _ = flat_to_state_and_input(flat, params)
    rotation = flat_to_reference(flat, params).rotation
    for i in range(40):
        np.testing.assert_allclose(RotationMatrix(RollPitchYaw(state[i, 3:6])).matrix(), rotation[i], atol=1e-12)
    assert np.all(rotation[:20, 2, 2] < 0) and np.all(rotation[20:, 2, 2] > 0)
    np.testing.assert_allclose(state[20:, 5], flat[20:, 0, 3], rtol=0, atol=1e-12)   # (round-off of atan2)
    np.testing.assert_allclose(np.abs(state[:20, 5] - flat[:20, 0, 3]), np.pi, atol=1e-12)
