"""Frequency responses of a SwarmLinearization: Bode data, peak gains, bandwidth, delay.

``G(e^{j w H}) = C (e^{j w H} I - A)^-1 B + D`` on a grid of frequencies below the Nyquist
frequency pi / H, one sparse LU factorisation per frequency (``scipy.sparse.linalg.splu``:
the swarm's A is sparse, so this scales with N, not N^3).
"""

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu


def frequency_grid(period, low=0.01, points=160):
    """rad/s, log-spaced from ``low`` to 0.98 of the Nyquist frequency pi / period."""
    return np.logspace(np.log10(low), np.log10(0.98 * np.pi / period), points)


def response(linearization, input_name, output_matrix, omegas, columns=None, feedthrough=None):
    """``(len(omegas), k, m)`` complex: ``output_matrix`` (k x n, sparse or dense) times the
    state response to input ``input_name`` (its ``columns``, default all) plus ``feedthrough``
    (k x m, or None)."""
    A = linearization.A.tocsc()
    B = linearization.B[input_name].tocsc()
    if columns is not None:
        B = B[:, columns]
    B = B.toarray()
    C = sp.csr_matrix(output_matrix)
    identity = sp.identity(A.shape[0], format="csc")
    out = np.empty((len(omegas), C.shape[0], B.shape[1]), dtype=complex)
    for i, omega in enumerate(omegas):
        z = np.exp(1j * omega * linearization.period)
        solve = splu((z * identity - A).tocsc())
        out[i] = C @ solve.solve(B.astype(complex))
        if feedthrough is not None:
            out[i] += np.asarray(feedthrough.toarray() if sp.issparse(feedthrough) else feedthrough)
    return out


def bandwidth(omegas, gains):
    """rad/s where ``|gains|`` first falls below its low-frequency value / sqrt(2) (None if it
    never does on the grid); linear interpolation in log frequency."""
    magnitude = np.abs(gains)
    below = np.flatnonzero(magnitude < magnitude[0] / np.sqrt(2.0))
    if below.size == 0:
        return None
    k = below[0]
    if k == 0:
        return float(omegas[0])
    target = magnitude[0] / np.sqrt(2.0)
    f = (magnitude[k - 1] - target) / (magnitude[k - 1] - magnitude[k])
    return float(np.exp(np.log(omegas[k - 1]) + f * (np.log(omegas[k]) - np.log(omegas[k - 1]))))


def low_frequency_delay(omegas, gains):
    """s, the group delay -d phase / d omega over the two lowest frequencies (where the response
    is a pure delay to first order)."""
    phase = np.unwrap(np.angle(gains[:2]))
    return float(-(phase[1] - phase[0]) / (omegas[1] - omegas[0]))


def peak(omegas, gains):
    """``(peak |gain|, rad/s where it is)`` on the grid."""
    magnitude = np.abs(gains)
    k = int(np.argmax(magnitude))
    return float(magnitude[k]), float(omegas[k])
