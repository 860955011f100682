"""The brake and the exact facts about its future, against a fine simulation of the brake."""

import numpy as np
import pytest
import scipy.linalg

from drake_vrb.safety.braking import brake_accel_range, brake_design, brake_dip, brake_matrices

OMEGA = 8.0


def simulate_brake(states, seconds=4.0, dt=1.0 / 2000.0):
    """Positions and accelerations of the 1-D brake from ``states`` (M, 4) = (v, a, j, s), at
    ``dt`` for ``seconds``: ``(positions (T, M), accelerations (T, M))``."""
    _, A, _ = brake_matrices(OMEGA)
    step = scipy.linalg.expm(A * dt)
    x = np.c_[np.zeros(len(states)), states]
    positions, accelerations = [], []
    for _ in range(int(seconds / dt)):
        positions.append(x[:, 0].copy())
        accelerations.append(x[:, 2].copy())
        x = x @ step.T
    return np.array(positions), np.array(accelerations)


@pytest.fixture(scope="module")
def states():
    rng = np.random.default_rng(0)
    z = rng.normal(size=(600, 4)) * np.array([2.0, 4.0, 30.0, 300.0])
    z[:120, 2:] = 0.0  # cruise and acceleration only
    return z


def test_dip_is_the_exact_lowest_future_point(states):
    positions, _ = simulate_brake(states)
    true_dip = -np.minimum(positions.min(axis=0), 0.0)
    dip = brake_dip(states, OMEGA)
    assert np.all(dip >= true_dip - 1e-12)  # never optimistic ...
    assert np.all(dip <= true_dip + 1e-5)  # ... and tight (the simulation's sampling error)
    moving_away = states[:, 0] > 0
    moving_away &= (states[:, 1:] == 0).all(axis=1)
    assert np.all(dip[moving_away] == 0.0)  # one-sided: moving away costs nothing


def test_acceleration_range_is_exact(states):
    _, accelerations = simulate_brake(states)
    high, low = brake_accel_range(states, OMEGA)
    assert np.all(high >= accelerations.max(axis=0) - 1e-9) and np.all(low <= accelerations.min(axis=0) + 1e-9)
    assert np.all(high <= accelerations.max(axis=0) + 1e-3) and np.all(low >= accelerations.min(axis=0) - 1e-3)


def test_path_bound_is_a_lyapunov_bound_of_the_whole_braking_path(states):
    design = brake_design(OMEGA, 1.0 / 64.0, 3.0)
    Ay, _, _ = brake_matrices(OMEGA)
    lmi = Ay.T @ design.P + design.P @ Ay + 2.0 * design.nu * design.P
    assert np.linalg.eigvalsh(0.5 * (lmi + lmi.T)).max() <= 1e-9 * np.abs(design.P).max()
    positions, _ = simulate_brake(states)
    path = np.abs(np.diff(positions, axis=0)).sum(axis=0)
    assert np.all(design.path_bound(states) >= path - 1e-9)
    assert np.all(design.dip_bound(states) >= brake_dip(states, OMEGA) - 1e-12)


def test_one_tick_steps_are_the_exact_discretisations():
    period = 1.0 / 64.0
    design = brake_design(OMEGA, period, 3.0)
    _, A, gains = brake_matrices(OMEGA)
    np.testing.assert_allclose(design.phi_brake, scipy.linalg.expm(A * period), atol=1e-14)
    np.testing.assert_allclose(gains, [4096.0, 2048.0, 384.0, 32.0])  # (s + 8)^4
    # The re-joining chain at rest on its target stays there: d = c = (q, 0, ...) is a fixed point.
    q = 0.7
    d = np.array([q, 0, 0, 0, 0])
    np.testing.assert_allclose(design.phi_rejoin @ d + design.gamma_rejoin * design.rejoin_gains[0] * q, d,
                               atol=1e-12)


def test_the_path_bound_is_about_1_34_times_the_stop_from_cruise():
    """BrakeDesign: from cruise at v the brake stops in 4 v / omega; the Lyapunov path bound
    is about 1.34 times that (brake_design's docstring), to the two digits it gives."""
    design = brake_design(OMEGA, 1.0 / 64.0, 3.0)
    for v in (0.5, 3.0):
        positions, _ = simulate_brake(np.array([[v, 0.0, 0.0, 0.0]]))
        assert positions[-1, 0] == pytest.approx(4 * v / OMEGA, rel=1e-6)
        assert design.path_bound(np.array([v, 0.0, 0.0, 0.0])) / (4 * v / OMEGA) == pytest.approx(1.34, abs=0.005)


def test_the_pre_test_gains_are_the_unit_responses_peaks_inflated_by_1_percent():
    """disp_gain and acc_gain: the largest |displacement| and |acceleration| of the brake from
    each unit state e_k, inflated by 1 % (plus 1e-12). Both this simulation (at 1/2000 s) and
    the design's sampling miss a peak by a relative (omega dt)^2 / 8 < 1e-5: the gains are 1.01
    times the simulated peaks to 1e-5."""
    design = brake_design(OMEGA, 1.0 / 64.0, 3.0)
    positions, accelerations = simulate_brake(np.eye(4), seconds=5.0)
    for gain, peak in ((design.disp_gain, np.abs(positions).max(axis=0)),
                       (design.acc_gain, np.abs(accelerations).max(axis=0))):
        assert np.all(gain >= peak) and np.all(np.abs(gain - 1e-12 - 1.01 * peak) <= 1e-5 * 1.01 * peak)


@pytest.mark.parametrize("scale", [1e-6, 1e-3, 1e3, 1e6])
def test_the_dip_and_the_acceleration_range_scale_with_the_state(states, scale):
    """The brake is linear: from ``scale`` times a state its lowest point and its acceleration's
    extremes are ``scale`` times those -- whichever branch of the root finder a state's
    coefficients take at that scale (micrometres per second to kilometres), also for states
    whose braked velocity is a quadratic (its cubic term cancelled by the snap). Allowed: 1e4 eps
    of the largest value, the round-off of the closed forms at the roots (a few tens of eps)."""
    quadratic = states[120:240].copy()
    b0, b1 = quadratic[:, 0], quadratic[:, 1] / OMEGA + quadratic[:, 0]
    b2 = 0.5 * (quadratic[:, 2] / OMEGA ** 2 + 2 * b1 - b0)
    quadratic[:, 3] = -OMEGA ** 3 * (6 * b2 - 3 * b1 + b0)          # b3 = 0
    states = np.concatenate([states, quadratic])
    dip, (high, low) = brake_dip(states, OMEGA), brake_accel_range(states, OMEGA)
    scaled_high, scaled_low = brake_accel_range(scale * states, OMEGA)
    eps = np.finfo(float).eps
    np.testing.assert_allclose(brake_dip(scale * states, OMEGA) / scale, dip, rtol=0, atol=1e4 * eps * dip.max())
    for scaled, value in ((scaled_high, high), (scaled_low, low)):
        np.testing.assert_allclose(scaled / scale, value, rtol=0, atol=1e4 * eps * np.abs(value).max())
