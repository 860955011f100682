"""Polynomial tables shared by the minimum-snap keyframes and the formation transformations.

Both write trajectories as polynomials in a normalised time (``s`` or ``u`` in [0, 1]) whose
derivatives at the ends are the jets the pieces join with.
"""

import math

import numpy as np

MAX_DEGREE = 10  # highest polynomial degree used (the transformations' layering bump)
# FACTORIALS[k] = k!, k = 0..MAX_DEGREE.
FACTORIALS = np.array([math.factorial(k) for k in range(MAX_DEGREE + 1)], dtype=float)
# FALLING[r, k] = k! / (k - r)! (0 for k < r): d^r/du^r u^k = FALLING[r, k] u^(k - r).
FALLING = np.array([[math.perm(k, r) for k in range(MAX_DEGREE + 1)]
                    for r in range(MAX_DEGREE + 1)], dtype=float)


def powers(u, degree=MAX_DEGREE):
    """``u ** [0, 1, ..., degree]`` on a new last axis."""
    return np.asarray(u, dtype=float)[..., None] ** np.arange(degree + 1)
