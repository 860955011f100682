"""Wind: a constant mean plus Dryden turbulence (MIL-F-8785C), one spatially correlated field
per run, frozen and carried by the mean wind (Taylor's hypothesis), sampled at every quad.

RotorPy's ``DrydenGust`` gives each vehicle its own three filtered noise processes, so two quads
side by side feel independent gusts. Here the gusts are one field in space: the Dryden spectra
are the one-dimensional spectra of an isotropic random field whose longitudinal correlation is
``exp(-r / L)``, with the three-dimensional energy spectrum

    E(k) = (8 sigma^2 L / pi) (k L)^4 / (1 + (k L)^2)^3,

and such a field is drawn as a sum of random Fourier modes (Kraichnan 1970): M wave vectors
``k_m`` with magnitudes at stratified quantiles of E (so every band of the spectrum is
represented in every draw) and uniform directions, each with an amplitude of
``sqrt(6 / M)`` sigma across its wave vector (a divergence-free field) and a random phase.
Along the mean wind (Taylor) a fixed point then sees, on average over draws, exactly
MIL-F-8785C's spectra: longitudinal ``Phi_u(W) = sigma_u^2 (2 L_u / pi) / (1 + (L_u W)^2)``,
lateral and vertical ``Phi_v(W) = sigma_v^2 (L_v / pi) (1 + 3 (L_v W)^2) / (1 + (L_v W)^2)^2``
(W = omega / V rad/m), and two points r apart across the wind are correlated as
``(1 - r / (2 L)) exp(-r / L)`` (tests/environment/test_wind.py checks both). MIL-F-8785C's
low-altitude length scales differ per component (``L_u = L_v`` but ``L_w = h``), so each
distinct length scale has its own field, which gives the components that use it.

Frames: the wind frame has x along the horizontal mean wind, z up (MIL-F-8785C's u, v, w);
gusts are returned in the world frame. The field moves with the whole mean wind (vertical
component included).
"""

import dataclasses
import math

import numpy as np
from numba import types
from pydrake.systems.framework import LeafSystem

from drake_vrb.math import compiled
from drake_vrb.math.checks import check_num_quads, check_positive
from drake_vrb.math.compiled import F8, IN1, IN2, IN2_STRIDED, OUT2, kernel
from drake_vrb.math.layouts import POSITION, STATE_SIZE, XYZ
from drake_vrb.math.ports import vector_view

FOOT = 0.3048  # m


def mil_length_scales(altitude):
    """``(L_u, L_v, L_w)`` m at ``altitude`` m, MIL-F-8785C's low-altitude model (as RotorPy's
    ``DrydenWind``): ``L_w = h``, ``L_u = L_v = h / (0.177 + 0.000823 h)^1.2`` with h in feet."""
    h = altitude / FOOT
    horizontal = h / (0.177 + 0.000823 * h) ** 1.2
    return horizontal * FOOT, horizontal * FOOT, h * FOOT


def longitudinal_spectrum(omega, sigma, length, speed):
    """One-sided temporal Dryden spectrum of the along-wind component, (m/s)^2 / (rad/s), at
    ``omega`` rad/s, seen at a fixed point in a field carried at ``speed`` m/s."""
    x = length * np.asarray(omega) / speed
    return sigma ** 2 * (2.0 * length / (math.pi * speed)) / (1.0 + x * x)


def transverse_spectrum(omega, sigma, length, speed):
    """One-sided temporal Dryden spectrum of a cross-wind component (lateral or vertical)."""
    x = length * np.asarray(omega) / speed
    return sigma ** 2 * (length / (math.pi * speed)) * (1.0 + 3.0 * x * x) / (1.0 + x * x) ** 2


def transverse_correlation(separation, length):
    """Correlation coefficient of an along-wind gust component at two points ``separation`` m
    apart across it, ``g(r) = (1 - r / 2L) exp(-r / L)``."""
    r = np.asarray(separation) / length
    return (1.0 - 0.5 * r) * np.exp(-r)


def energy_cdf(x):
    """Share of the isotropic Dryden field's energy below wavenumber ``x / L``."""
    x = np.asarray(x, dtype=float)
    return (16.0 / (3.0 * math.pi)) * (0.375 * np.arctan(x) - (5.0 * x ** 3 + 3.0 * x) / (8.0 * (1.0 + x * x) ** 2))


def energy_quantile(q):
    """Inverse of :func:`energy_cdf` (bisection in log x, to round-off)."""
    q = np.asarray(q, dtype=float)
    lo, hi = np.full(q.shape, -12.0), np.full(q.shape, 12.0)
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        below = energy_cdf(np.exp(mid)) < q
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    return np.exp(0.5 * (lo + hi))


def _unit_vectors(rng, count):
    z = rng.uniform(-1.0, 1.0, count)
    angle = rng.uniform(0.0, 2.0 * math.pi, count)
    s = np.sqrt(1.0 - z * z)
    return np.c_[s * np.cos(angle), s * np.sin(angle), z]


@dataclasses.dataclass(frozen=True, eq=False)
class TurbulenceField:
    """The gusts of one run as Fourier modes in the world frame: the gust at point p and time t
    is ``sum_m amplitude_m cos(k_m . p - omega_m t + phase_m)`` (m/s), ``omega_m = k_m . V``.

    Attributes: ``wavenumbers`` ``(M, 3)`` rad/m, ``amplitudes`` ``(M, 3)`` m/s, ``phases``
    ``(M,)`` rad, ``frequencies`` ``(M,)`` rad/s, all read-only.
    """

    wavenumbers: np.ndarray
    amplitudes: np.ndarray
    phases: np.ndarray
    frequencies: np.ndarray

    @classmethod
    def dryden(cls, mean, sigma, length_scales, modes, rng):
        """Draw the field (module docstring): ``mean`` (3,) world m/s (its horizontal part sets
        the wind frame, it carries the field), ``sigma`` (3,) and ``length_scales`` (3,) of
        ``[u, v, w]``, ``modes`` per distinct length scale, ``rng`` a numpy Generator."""
        mean, sigma, lengths = (np.asarray(a, dtype=float) for a in (mean, sigma, length_scales))
        heading = math.atan2(mean[1], mean[0])
        c, s = math.cos(heading), math.sin(heading)
        R_WA = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])  # wind frame A to world
        parts = []
        for length in sorted(set(lengths[sigma > 0].tolist())):
            mask = np.where((lengths == length) & (sigma > 0), sigma, 0.0)
            x = energy_quantile((np.arange(modes) + rng.uniform(size=modes)) / modes)
            direction = _unit_vectors(rng, modes)
            across = np.cross(direction, _unit_vectors(rng, modes))
            across /= np.linalg.norm(across, axis=1, keepdims=True)
            k_A = (x / length)[:, None] * direction
            amplitude_A = math.sqrt(6.0 / modes) * across * mask
            parts.append((k_A @ R_WA.T, amplitude_A @ R_WA.T, rng.uniform(0.0, 2.0 * math.pi, modes)))
        if not parts:
            raise ValueError("TurbulenceField: no component has a positive sigma")
        wavenumbers, amplitudes, phases = (np.ascontiguousarray(np.concatenate(p)) for p in zip(*parts))
        frequencies = wavenumbers @ mean
        for array in (wavenumbers, amplitudes, phases, frequencies):
            array.setflags(write=False)
        return cls(wavenumbers, amplitudes, phases, frequencies)

    def velocity(self, points, time):
        """``(N, 3)`` gusts (world, m/s) at ``points`` ``(N, 3)`` at ``time`` s (numpy)."""
        angle = np.asarray(points) @ self.wavenumbers.T + (self.phases - time * self.frequencies)
        return np.cos(angle) @ self.amplitudes

    def velocity_compiled(self, points, time, out=None):
        """:meth:`velocity` by the compiled kernel when the kernels are enabled."""
        if not compiled.ENABLED:
            gusts = self.velocity(points, time)
            if out is None:
                return gusts
            out[...] = gusts
            return out
        out = np.empty((points.shape[0], XYZ)) if out is None else out
        gust_kernel(points, float(time), self.wavenumbers, self.amplitudes, self.phases, self.frequencies, out)
        return out


@kernel(types.void(IN2_STRIDED, F8, IN2, IN2, IN1, IN1, OUT2))
def gust_kernel(points, time, wavenumbers, amplitudes, phases, frequencies, out):
    """``TurbulenceField.velocity``: one pass over the quads, the modes in registers."""
    offsets = phases - time * frequencies
    for i in range(points.shape[0]):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        gx = gy = gz = 0.0
        for m in range(wavenumbers.shape[0]):
            c = math.cos(wavenumbers[m, 0] * px + wavenumbers[m, 1] * py + wavenumbers[m, 2] * pz + offsets[m])
            gx += amplitudes[m, 0] * c
            gy += amplitudes[m, 1] * c
            gz += amplitudes[m, 2] * c
        out[i, 0], out[i, 1], out[i, 2] = gx, gy, gz


class WindField(LeafSystem):
    """The wind at every quad: a constant mean plus the gusts of a :class:`TurbulenceField`.

    .. pydrake_system::

        name: WindField
        input_ports:
        - state
        output_ports:
        - wind_velocity

    ``state`` (12N): Drake quadrotor states (world, m); ``wind_velocity`` (3N): ``(N, 3)`` the
    air's velocity at each quad's centre (world frame, m/s), sampled from the positions every
    ``period`` s (and at initialization) and held: a discrete state. The gusts that matter
    to a quadrotor lie far below the sample rate (at 3 m/s and 1.5 m altitude, 98 % of
    MIL-F-8785C's vertical gust energy lies below 100 rad/s, the Nyquist rate of 1/32 s),
    and each field evaluation is a cosine per mode and quad.

    Args:
        num_quads: N.
        mean: (3,) m/s world.
        field: a TurbulenceField, or None for the mean alone.
        period: s between samples.
    """

    def __init__(self, num_quads, mean, field=None, period=1.0 / 32.0):
        super().__init__()
        self.num_quads = n = check_num_quads(num_quads, "WindField")
        self.mean = np.asarray(mean, dtype=float).reshape(XYZ)
        self.field = field
        self.period = check_positive(period, "WindField period")
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE * n)
        index = self.DeclareDiscreteState(np.tile(self.mean, n))
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._calc_wind)
        self.DeclareInitializationDiscreteUpdateEvent(self._calc_wind)
        self._wind_port = self.DeclareStateOutputPort("wind_velocity", index)

    def get_state_input_port(self):
        return self._state_port

    def get_wind_velocity_output_port(self):
        return self._wind_port

    def wind(self, positions, time):
        """``(N, 3)`` wind (world, m/s) at ``positions`` ``(N, 3)`` at ``time`` s."""
        if self.field is None:
            return np.broadcast_to(self.mean, np.shape(positions)).copy()
        return self.field.velocity_compiled(positions, time) + self.mean

    def _calc_wind(self, context, discrete_state):
        positions = vector_view(self._state_port, context).reshape(self.num_quads, STATE_SIZE)[:, POSITION]
        discrete_state.get_mutable_vector(0).set_value(self.wind(positions, context.get_time()).reshape(-1))
