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


def responses(linearization, requests, omegas):
    """Frequency responses for several ``requests`` with one sparse LU factorisation per
    frequency: each request ``(input name, columns or None, output matrix k x n)`` gives a
    ``(len(omegas), k, m)`` complex array (no feedthrough: the swarm's outputs are states)."""
    A = linearization.A.tocsc()
    identity = sp.identity(A.shape[0], format="csc")
    inputs = [linearization.B[name].tocsc() if columns is None else linearization.B[name].tocsc()[:, columns]
              for name, columns, _ in requests]
    stacked = sp.hstack(inputs).toarray().astype(complex) if inputs else np.zeros((A.shape[0], 0))
    splits = np.cumsum([b.shape[1] for b in inputs])[:-1]
    outputs = [sp.csr_matrix(matrix) for _, _, matrix in requests]
    out = [np.empty((len(omegas), C.shape[0], b.shape[1]), dtype=complex) for C, b in zip(outputs, inputs)]
    for i, omega in enumerate(omegas):
        z = np.exp(1j * omega * linearization.period)
        solved = np.split(splu((z * identity - A).tocsc()).solve(stacked), splits, axis=1)
        for k, (C, x) in enumerate(zip(outputs, solved)):
            out[k][i] = C @ x
    return out


def response(linearization, input_name, output_matrix, omegas, columns=None):
    """``(len(omegas), k, m)`` complex: ``output_matrix`` (k x n) times the state response to
    input ``input_name`` (its ``columns``, default all)."""
    return responses(linearization, [(input_name, columns, output_matrix)], omegas)[0]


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
