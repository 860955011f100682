"""The gust field against MIL-F-8785C: variances, temporal spectra along the wind, correlation
across it, Taylor's frozen field, and the WindField system.

Ensemble figures are averaged over seeds; each tolerance is 4 standard errors of that average
(estimated from the seeds' spread), so a correct field fails with a probability below 1e-4
per check, and a wrong spectrum (e.g. a factor 2 in a length scale) fails by many errors."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource
from scipy import integrate

from drake_vrb.environment.wind import (
    FOOT,
    TurbulenceField,
    WindField,
    energy_cdf,
    energy_quantile,
    longitudinal_spectrum,
    mil_length_scales,
    transverse_correlation,
    transverse_spectrum,
)
from drake_vrb.math import compiled

MEAN = np.array([3.0, 4.0, 0.0])  # 5 m/s, heading 53 deg: the wind frame is not the world's
SIGMA = np.array([0.8, 0.6, 0.4])
LENGTHS = np.array([12.0, 12.0, 2.0])
SEEDS = 300


def fields(modes=32, seeds=SEEDS):
    return [TurbulenceField.dryden(MEAN, SIGMA, LENGTHS, modes, np.random.default_rng(seed)) for seed in range(seeds)]


def wind_frame_amplitudes(field):
    """``(M, 3)`` mode amplitudes in the wind frame (x along the mean wind)."""
    heading = math.atan2(MEAN[1], MEAN[0])
    c, s = math.cos(heading), math.sin(heading)
    return field.amplitudes @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def within_standard_errors(samples, expected, errors=4.0):
    samples = np.asarray(samples)
    mean = samples.mean(axis=0)
    standard_error = samples.std(axis=0, ddof=1) / math.sqrt(len(samples))
    assert np.all(np.abs(mean - expected) <= errors * standard_error + 1e-12), (mean, expected, standard_error)


def test_mil_length_scales_meet_the_high_altitude_model_at_1000_ft():
    """MIL-F-8785C's low-altitude scales reach 1000 ft for every component at 1000 ft, where the
    medium/high-altitude model takes over; L_w = h below."""
    np.testing.assert_allclose(mil_length_scales(1000 * FOOT), [1000 * FOOT] * 3, rtol=1e-12)
    lu, lv, lw = mil_length_scales(3.0)
    assert lw == pytest.approx(3.0) and lu == lv == pytest.approx(3.0 / (0.177 + 0.000823 * 3.0 / FOOT) ** 1.2)


def test_energy_cdf_is_the_dryden_energy_spectrum():
    """dF/dx (central differences, error ~1e-9) equals the normalized E(k L) = (16 / 3 pi)
    x^4 / (1 + x^2)^3, F runs from 0 to 1, and the quantile inverts it to round-off."""
    x = np.geomspace(0.1, 1e3, 50)  # below, the closed form cancels (F ~ x^5 / 5 from terms ~ x)
    h = 1e-5 * x
    np.testing.assert_allclose((energy_cdf(x + h) - energy_cdf(x - h)) / (2 * h),
                               16 / (3 * math.pi) * x ** 4 / (1 + x * x) ** 3, rtol=1e-6)
    assert energy_cdf(0.0) == 0.0 and energy_cdf(1e12) == pytest.approx(1.0, abs=1e-11)
    q = np.linspace(0.01, 0.99, 20)
    np.testing.assert_allclose(energy_cdf(energy_quantile(q)), q, rtol=1e-12)


def test_each_component_has_its_sigma():
    """Variance of each wind-frame component (the modes' sum of squared amplitudes / 2) over
    seeds: sigma^2 of u, v, w."""
    variances = [(wind_frame_amplitudes(f) ** 2).sum(axis=0) / 2 for f in fields()]
    within_standard_errors(variances, SIGMA ** 2)


@pytest.mark.parametrize("component", [0, 1, 2], ids=["u", "v", "w"])
def test_spectra_along_the_wind_are_mil_f_8785c(component):
    """A fixed point sees mode m at frequency |k_m . V|; the power of each octave band of
    frequency, over seeds, equals the integral of MIL-F-8785C's spectrum over the band
    (longitudinal for u, transverse for v and w)."""
    speed = float(np.linalg.norm(MEAN))
    length = LENGTHS[component]
    spectrum = longitudinal_spectrum if component == 0 else transverse_spectrum
    edges = speed / length * np.geomspace(1 / 16, 64, 11)
    expected = [integrate.quad(spectrum, a, b, args=(SIGMA[component], length, speed))[0]
                for a, b in zip(edges[:-1], edges[1:])]
    powers = []
    for f in fields():
        omega = np.abs(f.frequencies)
        power = wind_frame_amplitudes(f)[:, component] ** 2 / 2
        powers.append([power[(omega >= a) & (omega < b)].sum() for a, b in zip(edges[:-1], edges[1:])])
    within_standard_errors(powers, expected)


@pytest.mark.parametrize("separation", [0.25, 0.5, 1.0, 2.0])
def test_neighbours_across_the_wind_feel_correlated_gusts(separation):
    """Covariance of the along-wind gust at two points ``separation`` L_u apart across the wind
    (each field's exact covariance, sum_m A_m^2 / 2 cos(k_m . r)) over seeds: sigma_u^2 g(r)."""
    heading = math.atan2(MEAN[1], MEAN[0])
    r = separation * LENGTHS[0] * np.array([-math.sin(heading), math.cos(heading), 0.0])
    covariances = [(wind_frame_amplitudes(f)[:, 0] ** 2 / 2 * np.cos(f.wavenumbers @ r)).sum() for f in fields()]
    within_standard_errors(covariances, SIGMA[0] ** 2 * transverse_correlation(separation * LENGTHS[0], LENGTHS[0]))


def test_the_field_is_frozen_and_carried_by_the_mean_wind():
    """Taylor: the gust at p + V dt at t + dt is the gust at p at t (to round-off of the phases,
    1e-12 of the field's scale)."""
    field = fields(seeds=1)[0]
    points = np.random.default_rng(5).uniform(-20, 20, (30, 3))
    np.testing.assert_allclose(field.velocity(points + 0.7 * MEAN, 3.7), field.velocity(points, 3.0), atol=1e-11)


def test_the_compiled_field_equals_numpy():
    """Kernel against numpy: the same terms summed in another order (1e-12 of the field)."""
    field = fields(seeds=1)[0]
    points = np.random.default_rng(6).uniform(-50, 50, (40, 3))
    with compiled.use_kernels(True):
        fast = field.velocity_compiled(points, 12.5)
    np.testing.assert_allclose(fast, field.velocity(points, 12.5), atol=1e-12)


def test_a_seed_draws_one_field():
    a, b = (TurbulenceField.dryden(MEAN, SIGMA, LENGTHS, 8, np.random.default_rng(1)) for _ in range(2))
    np.testing.assert_array_equal(a.wavenumbers, b.wavenumbers)
    c = TurbulenceField.dryden(MEAN, SIGMA, LENGTHS, 8, np.random.default_rng(2))
    assert not np.allclose(a.phases, c.phases)


def test_wind_field_samples_at_the_quads_and_holds():
    """The system's output: mean + field at the quads' positions at the last sample time, held
    between samples (sampled every 1/32 s and at initialization)."""
    field = fields(seeds=1)[0]
    state = np.zeros((3, 12))
    state[:, :3] = [[0, 0, 1], [5, 0, 1], [0, 5, 3]]
    builder = DiagramBuilder()
    wind = builder.AddSystem(WindField(3, MEAN, field, period=1 / 32))
    source = builder.AddSystem(ConstantVectorSource(state.reshape(-1)))
    builder.Connect(source.get_output_port(), wind.get_state_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.Initialize()
    context = wind.GetMyContextFromRoot(simulator.get_context())
    port = wind.get_wind_velocity_output_port()
    np.testing.assert_allclose(port.Eval(context).reshape(3, 3), MEAN + field.velocity(state[:, :3], 0.0), atol=1e-12)
    simulator.AdvanceTo(0.1)  # last sample at 3/32 s
    np.testing.assert_allclose(port.Eval(context).reshape(3, 3), MEAN + field.velocity(state[:, :3], 3 / 32),
                               atol=1e-12)
