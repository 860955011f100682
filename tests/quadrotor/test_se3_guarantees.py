"""The SE(3) controller's documented gains and the rotor clamp's report, where the other
tests do not reach: a wrench over the rotor limits with none below zero, and a zero one."""

import numpy as np

from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.quadrotor.se3 import ControllerGains, allocate_rotors


def test_the_default_gains_are_the_documented_ones():
    """ControllerGains: position as RotorPy's SE3Control, attitude kR = 544 with kw = 2 sqrt(kR)
    (natural frequency 23 rad/s, damping ratio 1)."""
    gains = ControllerGains()
    assert (gains.kp, gains.kv) == ([6.5, 6.5, 15.0], [4.0, 4.0, 9.0])
    assert gains.kR == [544.0] * 3
    np.testing.assert_allclose(gains.kw, 2.0 * np.sqrt(gains.kR), rtol=1e-3)


def test_a_clamp_is_reported_for_exactly_the_quads_it_changes():
    """Quads asking for more than the rotors give (and none for less than zero) are clamped and
    reported; a hovering quad and one asking for nothing (u = 0, a limit, not beyond it) are not."""
    params = QuadrotorParams()
    hover = params.mass * params.gravity
    wrench = np.array([[hover, 0.0, 0.0, 0.0], [5.0 * hover, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    u, clamped = allocate_rotors(wrench, params)
    assert clamped.tolist() == [False, True, False]
    np.testing.assert_allclose(u[1], params.max_rotor_thrust)
    np.testing.assert_allclose(u[0], hover / (4 * params.force_constant))
    assert not u[2].any()
