"""The wake model against momentum theory and the round jet it is built from, and its
compiled sweep against the numpy pairs."""

import math

import numpy as np
import pytest
from scipy import integrate

from drake_vrb.environment.downwash import DownwashField, WakeModel, wake_kernel, wake_speeds, wake_velocities

WAKE = WakeModel(rotor_radius=0.075, depth=3.0)
T = 7.6  # N, Drake's default quadrotor at hover


def test_centreline_starts_at_the_slipstream_and_decays_as_the_jet():
    """At the rotors: momentum theory's far-wake speed 2 v_h, v_h = sqrt(T / (2 rho A)); below:
    the round jet's B sqrt(4 T / (pi rho)) / (d + d_0), i.e. 1 / d far below."""
    rho, area = WAKE.air_density, 4 * math.pi * WAKE.rotor_radius ** 2
    slip = 2 * math.sqrt(T / (2 * rho * area))
    assert wake_speeds(T, 1e-9, 0.0, WAKE) == pytest.approx(slip, rel=1e-8)
    d0 = 5.8 * math.sqrt(2 * area / math.pi)
    for d in (0.5, 1.0, 2.0):
        assert wake_speeds(T, d, 0.0, WAKE) == pytest.approx(5.8 * math.sqrt(4 * T / (math.pi * rho)) / (d + d0),
                                                             rel=1e-12)


def test_profile_half_width_and_cut():
    """Half the centreline speed at r_half = sqrt(2) r_p + S d; zero above the quad, beyond
    three half-widths, below the depth, and with no thrust; faded smoothly near the depth."""
    d = 1.5
    half = math.sqrt(2) * WAKE.rotor_radius + 0.094 * d
    centre = wake_speeds(T, d, 0.0, WAKE)
    assert wake_speeds(T, d, half, WAKE) == pytest.approx(centre / 2, rel=1e-12)
    assert wake_speeds(T, -0.5, 0.0, WAKE) == 0 and wake_speeds(T, d, 3.01 * half, WAKE) == 0
    assert wake_speeds(T, 3.0, 0.0, WAKE) == 0 and wake_speeds(0.0, d, 0.0, WAKE) == 0
    fade = wake_speeds(T, np.linspace(2.3, 3.0, 50), 0.0, WAKE)
    assert np.all(np.diff(fade) <= 0) and fade[-1] == 0.0


def test_jet_carries_the_quads_momentum_flux():
    """The Gaussian jet's momentum flux rho int u^2 dA at depth d (quadrature of the model's own
    profile) is close to the thrust, tending to 2 B^2 S^2 / ln 2 = 0.86 of it far below
    (Pope's constants describe the mean flow; turbulence carries the rest)."""
    d = 2.0
    flux = integrate.quad(lambda r: WAKE.air_density * wake_speeds(T, d, r, WAKE) ** 2 * 2 * math.pi * r, 0, 2)[0]
    half = math.sqrt(2) * WAKE.rotor_radius + 0.094 * d
    d0 = 5.8 * math.sqrt(2 * 4 * math.pi * WAKE.rotor_radius ** 2 / math.pi)
    # rho u_c^2 pi r_half^2 / (2 ln 2) with u_c^2 = B^2 4 T / (pi rho (d + d_0)^2); the cut at three
    # half-widths drops 2^-18 of it.
    expected = T * 2 * 5.8 ** 2 / math.log(2) * (half / (d + d0)) ** 2
    assert flux == pytest.approx(expected, rel=1e-4)
    assert 0.7 * T < flux < 1.2 * T


def test_compiled_sweep_equals_the_numpy_pairs():
    """Random swarms with stacked quads: the kernel's sweep along x and the KD-tree pairs give
    the same sums (to round-off)."""
    rng = np.random.default_rng(0)
    for n in (1, 2, 50, 300):
        positions = np.c_[rng.uniform(-5, 5, (n, 2)), rng.uniform(0, 4, n)]
        positions[: n // 3, :2] = positions[n // 3: 2 * (n // 3), :2] + rng.normal(scale=0.1, size=(n // 3, 2))
        thrusts = rng.uniform(0, 15, n)
        out = np.empty((n, 3))
        wake_kernel(positions, thrusts, WAKE.constants, out)
        np.testing.assert_allclose(out, wake_velocities(positions, thrusts, WAKE), rtol=1e-12, atol=1e-12)
        assert np.all(out[:, :2] == 0) and np.all(out[:, 2] <= 0)


def test_only_the_quads_below_feel_it():
    """Two quads 1 m apart vertically: the lower one is in the upper one's wake, the upper one
    feels nothing; a third 2 m to the side, nothing."""
    positions = np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 1.0], [2.0, 0.0, 1.0]])
    out = wake_velocities(positions, np.full(3, T), WAKE)
    np.testing.assert_allclose(out[1], [0, 0, -wake_speeds(T, 1.0, 0.0, WAKE)])
    np.testing.assert_array_equal(out[[0, 2]], 0.0)


def test_bad_wakes_are_refused():
    with pytest.raises(ValueError, match="depth"):
        WakeModel(0.075, 0.0)
    with pytest.raises(ValueError, match="force_constant"):
        DownwashField(2, WAKE, 0.0)
