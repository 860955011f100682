"""drake_vrb.math.jets against derivatives of the composed functions, computed independently.

Every input jet is the exact jet of a sum of sinusoids at t0; every output jet must equal the
derivatives 0..4 of the composed function of time, obtained here by differentiating a
high-degree Chebyshev fit of samples (accurate to ~1e-9 for these analytic functions).
"""

import numpy as np
import pytest

from drake_vrb.math import jets

T0 = 0.37
RNG = np.random.default_rng(12)


def chebyshev_derivatives(f, t0=T0, half_width=1.0, degree=28, samples=70):
    """Derivatives 0..4 at t0 of the scalar or array function f(t) (last axis: time)."""
    nodes = t0 + half_width * np.cos(np.pi * (np.arange(samples) + 0.5) / samples)
    values = np.asarray(f(nodes))
    flat = values.reshape(-1, samples)
    out = np.empty((flat.shape[0], 5))
    for i, row in enumerate(flat):
        series = np.polynomial.Chebyshev.fit(nodes, row, degree)
        out[i] = [series.deriv(k)(t0) if k else series(t0) for k in range(5)]
    return out.reshape(values.shape[:-1] + (5,))


class Sinusoids:
    """f(t) = c + sum_j a_j sin(w_j t + phi_j), elementwise over a shape."""

    def __init__(self, shape=(), offset=0.0):
        self.c = RNG.normal(size=shape) + offset
        self.a = RNG.normal(size=shape + (3,)) * 0.5
        self.w = RNG.uniform(0.5, 2.5, size=shape + (3,))
        self.phi = RNG.uniform(0, 2 * np.pi, size=shape + (3,))

    def __call__(self, t):
        """Samples at times ``t`` ``(S,)`` -> ``shape + (S,)``."""
        t = np.asarray(t, dtype=float)
        phase = self.w[..., None] * t + self.phi[..., None]
        return self.c[..., None] + (self.a[..., None] * np.sin(phase)).sum(axis=-2)

    def jet(self, t=T0):
        """Exact scalar jets (..., 5)."""
        k = np.arange(5)
        terms = self.a[..., None] * self.w[..., None] ** k * np.sin(
            self.w[..., None] * t + self.phi[..., None] + k * np.pi / 2)
        out = terms.sum(axis=-2)
        out[..., 0] += self.c
        return out


def test_reference_derivatives_are_accurate():
    f = Sinusoids()
    assert np.allclose(chebyshev_derivatives(f), f.jet(), rtol=0, atol=1e-8)


@pytest.mark.parametrize("op,fn", [
    (jets.mul, lambda x, y: x * y),
    (jets.div, lambda x, y: x / y),
])
def test_binary_ops(op, fn):
    a, b = Sinusoids((4,)), Sinusoids((4,), offset=6.0)  # b stays away from zero
    expected = chebyshev_derivatives(lambda t: fn(a(t), b(t)))
    assert np.allclose(op(a.jet(), b.jet()), expected, rtol=1e-7, atol=1e-7)


@pytest.mark.parametrize("op,fn", [
    (jets.sin, np.sin),
    (jets.cos, np.cos),
    (jets.sqrt, np.sqrt),
    (jets.reciprocal, lambda x: 1.0 / x),
    (lambda a: jets.power(a, -1.7), lambda x: x ** -1.7),
    (lambda a: jets.power(a, 2.5), lambda x: x ** 2.5),
])
def test_unary_ops(op, fn):
    a = Sinusoids((4,), offset=6.0)  # positive, for sqrt / power
    expected = chebyshev_derivatives(lambda t: fn(a(t)))
    assert np.allclose(op(a.jet()), expected, rtol=1e-7, atol=1e-7)


def test_compose_with_exp():
    a = Sinusoids((3,))
    e = np.exp(a.jet()[..., 0])
    result = jets.compose(np.stack([e] * 5, axis=-1), a.jet())
    expected = chebyshev_derivatives(lambda t: np.exp(a(t)))
    assert np.allclose(result, expected, rtol=1e-7, atol=1e-7)


def _vector_jet(f):
    return jets.as_vector_jet(f.jet())  # (..., d, 5) -> (..., 5, d)


def test_cross_and_dot():
    u, v = Sinusoids((2, 3)), Sinusoids((2, 3))
    expected_cross = chebyshev_derivatives(lambda t: np.cross(u(t), v(t), axis=-2))
    assert np.allclose(jets.cross(_vector_jet(u), _vector_jet(v)),
                       jets.as_vector_jet(expected_cross), rtol=1e-7, atol=1e-7)
    expected_dot = chebyshev_derivatives(lambda t: (u(t) * v(t)).sum(axis=-2))
    assert np.allclose(jets.dot(_vector_jet(u), _vector_jet(v)), expected_dot, atol=1e-7)


def test_normalize_and_norm():
    v = Sinusoids((2, 3), offset=3.0)
    unit, n = jets.normalize(_vector_jet(v))
    def norm_t(t):
        return np.sqrt((v(t) ** 2).sum(axis=-2))
    assert np.allclose(n, chebyshev_derivatives(norm_t), rtol=1e-7, atol=1e-7)
    expected = chebyshev_derivatives(lambda t: v(t) / norm_t(t)[..., None, :])
    assert np.allclose(unit, jets.as_vector_jet(expected), rtol=1e-7, atol=1e-7)


def test_matvec():
    m, v = Sinusoids((2, 3, 3)), Sinusoids((2, 3))
    matrix_jet = np.moveaxis(m.jet(), -1, -3)  # (2, 5, 3, 3)
    expected = chebyshev_derivatives(lambda t: np.einsum("...abt,...bt->...at", m(t), v(t)))
    assert np.allclose(jets.matvec(matrix_jet, _vector_jet(v)), jets.as_vector_jet(expected),
                       rtol=1e-7, atol=1e-7)


def test_evaluate_taylor_against_the_function():
    # Exact for quartics; for sinusoids the error is the Taylor remainder O(dt^5).
    coeffs = RNG.normal(size=(5, 2))
    poly = [np.polynomial.Polynomial(coeffs[:, i]) for i in range(2)]
    def quartic_jet(t):
        return np.array([[p.deriv(k)(t) if k else p(t) for p in poly] for k in range(5)])
    assert np.allclose(jets.evaluate_taylor(quartic_jet(0.3), 0.45), quartic_jet(0.75), atol=1e-12)
    f = Sinusoids((2,))
    dt = 1e-2
    moved = jets.evaluate_taylor(_vector_jet(f), dt)
    exact = jets.as_vector_jet(f.jet(T0 + dt))
    assert np.allclose(moved[0], exact[0], atol=1e-10)
    assert not np.allclose(moved[0], jets.as_vector_jet(f.jet())[0], atol=1e-6)
