"""Linear time-invariant chains and their exact discretisation.

The VRB's virtual dynamics, the deformation of each quad's local reference and the safety
layer's braking and re-joining are chains of real poles; discretised here exactly for a
zero-order-held input, once at construction, so every step is one matrix product.
"""

import numpy as np
import scipy.linalg


def companion(poles):
    """Companion matrix of ``prod (s - p)`` acting on ``[y, y', ..., y^(n-1)]``."""
    coefficients = np.real(np.poly(poles))  # monic, highest power first
    n = len(poles)
    F = np.zeros((n, n))
    F[:-1, 1:] = np.eye(n - 1)
    F[-1, :] = -coefficients[::-1][:n]
    return F


def zoh_discretize(F, G, period):
    """Exact zero-order-hold discretisation of ``x' = F x + G u``: returns ``(Phi, Gamma)`` with
    ``x[k+1] = Phi x[k] + Gamma u[k]`` (expm of the augmented matrix, Van Loan)."""
    n, m = G.shape
    augmented = np.zeros((n + m, n + m))
    augmented[:n, :n] = F
    augmented[:n, n:] = G
    exp = scipy.linalg.expm(augmented * period)
    return exp[:n, :n], exp[:n, n:]
