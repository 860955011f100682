"""Truncated derivative jets: a quantity together with its time derivatives 0..4.

A *jet* stores a signal and its derivatives stacked on one axis. Two layouts are used in
this package:

* scalar jets: shape ``(..., 5)``, derivative order on the LAST axis;
* vector jets: shape ``(..., 5, d)``, derivative order on the second-to-last axis, e.g. the
  ``(N, 5, 3)`` local positions of N quads (derivative order 0..4, xyz).

``as_scalar_jets`` / ``as_vector_jet`` convert between the two. All arithmetic below is the
exact Leibniz / Faa di Bruno rule truncated at order 4 (entries are derivatives, not Taylor
coefficients), so compositions such as Prop. 1/2 or the endogenous transformation are exact
to round-off without hand-derived chain rules.
"""

import numpy as np

from drake_vrb.math.layouts import JET_SIZE as SIZE

# BINOM[k, j] = C(k, j) for 0 <= j <= k <= 4.
BINOM = np.array([[1, 0, 0, 0, 0],
                  [1, 1, 0, 0, 0],
                  [1, 2, 1, 0, 0],
                  [1, 3, 3, 1, 0],
                  [1, 4, 6, 4, 1]], dtype=float)


def constant(value, shape=()):
    """Scalar jet ``(..., 5)`` of a constant (derivatives zero)."""
    value = np.broadcast_to(np.asarray(value, dtype=float), shape)
    out = np.zeros(value.shape + (SIZE,))
    out[..., 0] = value
    return out


def variable(value, velocity=1.0):
    """Scalar jet of ``value + velocity * t`` at t = 0."""
    value = np.asarray(value, dtype=float)
    out = np.zeros(value.shape + (SIZE,))
    out[..., 0] = value
    out[..., 1] = velocity
    return out


def mul(a, b):
    """Product of scalar jets ``(..., 5)`` (Leibniz rule)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    shape = np.broadcast_shapes(a.shape, b.shape)
    out = np.zeros(shape)
    for k in range(SIZE):
        acc = a[..., 0] * b[..., k]
        for j in range(1, k + 1):
            acc = acc + BINOM[k, j] * a[..., j] * b[..., k - j]
        out[..., k] = acc
    return out


def compose(f_derivs, a):
    """``f(a(t))`` from ``f_derivs`` ``(..., 5)`` = f, f', f'', f''', f'''' evaluated at a0.

    Faa di Bruno's formula up to order 4, with ``a`` a scalar jet ``(..., 5)``.
    """
    f0, f1, f2, f3, f4 = (f_derivs[..., k] for k in range(SIZE))
    a1, a2, a3, a4 = (a[..., k] for k in range(1, SIZE))
    out = np.empty(np.broadcast_shapes(f_derivs.shape, a.shape))
    out[..., 0] = f0
    out[..., 1] = f1 * a1
    out[..., 2] = f1 * a2 + f2 * a1 ** 2
    out[..., 3] = f1 * a3 + 3.0 * f2 * a1 * a2 + f3 * a1 ** 3
    out[..., 4] = (f1 * a4 + f2 * (4.0 * a1 * a3 + 3.0 * a2 ** 2)
                   + 6.0 * f3 * a1 ** 2 * a2 + f4 * a1 ** 4)
    return out


def sin(a):
    """sin of a scalar jet."""
    s, c = np.sin(a[..., 0]), np.cos(a[..., 0])
    return compose(np.stack([s, c, -s, -c, s], axis=-1), a)


def cos(a):
    """cos of a scalar jet."""
    s, c = np.sin(a[..., 0]), np.cos(a[..., 0])
    return compose(np.stack([c, -s, -c, s, c], axis=-1), a)


def power(a, p):
    """``a ** p`` for a scalar jet with ``a0 > 0`` (any real p)."""
    x = a[..., 0]
    coeffs = [1.0, p, p * (p - 1), p * (p - 1) * (p - 2), p * (p - 1) * (p - 2) * (p - 3)]
    derivs = np.stack([c * x ** (p - k) for k, c in enumerate(coeffs)], axis=-1)
    return compose(derivs, a)


def sqrt(a):
    """Square root of a scalar jet with ``a0 > 0``."""
    return power(a, 0.5)


def reciprocal(a):
    """``1 / a`` for a scalar jet with ``a0 != 0``."""
    x = a[..., 0]
    derivs = np.stack([1 / x, -1 / x ** 2, 2 / x ** 3, -6 / x ** 4, 24 / x ** 5], axis=-1)
    return compose(derivs, a)


def div(a, b):
    """``a / b`` for scalar jets."""
    return mul(a, reciprocal(b))


# ---- vector jets ``(..., 5, 3)`` ------------------------------------------------------------

def as_scalar_jets(v):
    """``(..., 5, d)`` vector jet -> ``(..., d, 5)`` stack of scalar jets."""
    return np.swapaxes(v, -1, -2)


def as_vector_jet(s):
    """``(..., d, 5)`` stack of scalar jets -> ``(..., 5, d)`` vector jet."""
    return np.swapaxes(s, -1, -2)


def dot(u, v):
    """Dot product of vector jets ``(..., 5, d)`` -> scalar jet ``(..., 5)``."""
    return mul(as_scalar_jets(u), as_scalar_jets(v)).sum(axis=-2)


def scale(s, v):
    """Scalar jet ``(..., 5)`` times vector jet ``(..., 5, d)``."""
    return as_vector_jet(mul(s[..., None, :], as_scalar_jets(v)))


def cross(u, v):
    """Cross product of 3-vector jets ``(..., 5, 3)``."""
    a, b = as_scalar_jets(u), as_scalar_jets(v)
    out = np.stack([mul(a[..., 1, :], b[..., 2, :]) - mul(a[..., 2, :], b[..., 1, :]),
                    mul(a[..., 2, :], b[..., 0, :]) - mul(a[..., 0, :], b[..., 2, :]),
                    mul(a[..., 0, :], b[..., 1, :]) - mul(a[..., 1, :], b[..., 0, :])], axis=-2)
    return as_vector_jet(out)


def norm(v):
    """Euclidean norm of a vector jet ``(..., 5, d)`` (non-zero) -> scalar jet ``(..., 5)``."""
    return sqrt(dot(v, v))


def normalize(v):
    """Unit vector jet ``v / |v|`` and the norm jet; ``v`` must not vanish."""
    n = norm(v)
    return scale(reciprocal(n), v), n


def matvec(m, v):
    """Matrix jet ``(..., 5, 3, 3)`` times vector jet ``(..., 5, 3)`` (Leibniz rule)."""
    out = np.zeros(np.broadcast_shapes(m.shape[:-1], v.shape))
    for k in range(SIZE):
        for j in range(k + 1):
            out[..., k, :] += BINOM[k, j] * np.einsum(
                "...ab,...b->...a", m[..., j, :, :], v[..., k - j, :])
    return out


def evaluate_taylor(jet, dt):
    """Value and derivatives at ``t + dt`` of the degree-4 Taylor polynomial of ``jet``.

    ``jet`` has the derivative order on axis -2 (vector jets) -- pass scalar jets as ``(..., 5, 1)``.
    """
    out = np.zeros_like(jet)
    fact = np.array([1.0, 1.0, 2.0, 6.0, 24.0])
    for k in range(SIZE):
        for j in range(k, SIZE):
            out[..., k, :] += jet[..., j, :] * dt ** (j - k) / fact[j - k]
    return out
