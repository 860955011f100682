"""The brake that the safety layer falls back on, and exact facts about its future.

The brake is one linear chain per axis on a reference's derivatives y = (v, a, j, s):
``p^(5) = -(k1 v + k2 a + k3 j + k4 s)`` with the characteristic polynomial ``(s + omega)^4``,
so a braked reference comes to rest smoothly (C4) from any state. Because the brake is the same
linear system on every axis, the component ``n . x`` of a braked jet along any fixed unit n is
itself the 1-D brake, and the difference of two braked jets brakes too. Its velocity is
``e^{-tau} (b0 + b1 tau + b2 tau^2 + b3 tau^3)`` with ``tau = omega t``, so the lowest point it
will ever reach (:func:`brake_dip`) and the extremes of its acceleration
(:func:`brake_accel_range`) are closed forms at the real roots of a cubic: exact, no sampling.

A Lyapunov matrix P (``A^T P + P A <= -2 nu P``, found by a small SDP with Drake's
MathematicalProgram) bounds the whole braking path, ``|p(inf) - p(0)| <= sqrt(y^T P y) / nu``;
it only sizes search radii. All functions are vectorized over rows.
"""

import dataclasses
import functools

import numpy as np
import scipy.linalg
from pydrake.solvers import MathematicalProgram, Solve

from drake_vrb.math.linear_chains import companion

_FACT = np.array([1.0, 1.0, 2.0, 6.0])


def brake_matrices(omega):
    """``(A_y (4, 4) on y = (v, a, j, s), A (5, 5) on the full jet, gains k (4,))``."""
    Ay = companion([-omega] * 4)
    A = np.zeros((5, 5))
    A[0, 1] = 1.0
    A[1:, 1:] = Ay
    return Ay, A, -Ay[-1].copy()


def lyapunov_P(Ay, nu, typical=None, method="sdp"):
    """P with A^T P + P A <= -2 nu P and P >= e1 e1^T, minimising sum of y^T P y over typical
    states (SDP) or a scaled Lyapunov solution (fallback)."""
    omega = -np.linalg.eigvals(Ay).real.mean()
    T = np.diag([1.0, omega, omega ** 2, omega ** 3])   # y = T z  (conditioning)
    Ti = np.linalg.inv(T)
    Az = Ti @ Ay @ T
    if typical is None:
        typical = np.array([[2, 0, 0, 0], [2, 3, 0, 0], [2, -3, 0, 0]], float)
    Sz = sum(np.outer(Ti @ y, Ti @ y) for y in typical) + 1e-6 * np.eye(4)
    if method == "sdp":
        prog = MathematicalProgram()
        Pz = prog.NewSymmetricContinuousVariables(4, "P")
        with np.errstate(invalid="ignore"):   # (numpy warns on symbolic object arrays)
            prog.AddPositiveSemidefiniteConstraint(-(Az.T @ Pz + Pz @ Az + 2 * nu * Pz))
            E = np.zeros((4, 4))
            E[0, 0] = 1.0  # e1 is unchanged by T (T[0,0] = 1)
            prog.AddPositiveSemidefiniteConstraint(Pz - E)
        prog.AddLinearCost(sum(Sz[i, j] * Pz[i, j] for i in range(4) for j in range(4)))
        result = Solve(prog)
        if not result.is_success():
            raise RuntimeError(f"SDP failed for nu = {nu}")
        P = Ti.T @ result.GetSolution(Pz) @ Ti
    else:
        Q = np.eye(4)
        Pz = scipy.linalg.solve_continuous_lyapunov((Az + nu * np.eye(4)).T, -Q)
        P = Ti.T @ Pz @ Ti
    P = 0.5 * (P + P.T)
    # exact validity with a small safety factor against solver tolerance:
    # shrink nu to what P really certifies, rescale so that (P^-1)_11 <= 1 exactly.
    L = np.linalg.cholesky(P)
    Li = np.linalg.inv(L)
    M = Li @ (Ay.T @ P + P @ Ay) @ Li.T
    nu_true = -0.5 * np.linalg.eigvalsh(0.5 * (M + M.T)).max()
    P = P * float(np.linalg.inv(P)[0, 0])
    return P, min(nu, nu_true)


@dataclasses.dataclass(frozen=True)
class BrakeDesign:
    """Constants of the brake and of the re-joining chain for one tick ``period``.

    Attributes:
        omega: 1/s, the brake's four poles at -omega (from (v, 0, 0, 0) the stop takes
            4 v / omega metres with peak deceleration 0.224 omega v).
        phi_brake: ``(5, 5)`` exact one-tick step of the brake on a jet.
        phi_rejoin, gamma_rejoin: ``(5, 5)``, ``(5,)`` exact ZOH step of the re-joining chain
            ``d^(5) = -K (d - c)`` (five poles at -rejoin_rate), input the target c.
        rejoin_gains: ``(5,)`` K.
        P, nu: the Lyapunov bound of the braking path (search radii only).
        disp_gain, acc_gain: ``(4,)`` sup over time of the brake's |displacement| and
            |acceleration| from the unit states e_k (cheap triangle-inequality pre-tests).
    """

    omega: float
    phi_brake: np.ndarray
    phi_rejoin: np.ndarray
    gamma_rejoin: np.ndarray
    rejoin_gains: np.ndarray
    P: np.ndarray
    nu: float
    disp_gain: np.ndarray
    acc_gain: np.ndarray

    def path_bound(self, y):
        """Braking path bound: ``y`` ``(..., 4)`` one component, or ``(..., 4, 3)`` summed."""
        return np.sqrt(np.maximum(_quadratic(self.P, y), 0.0)) / self.nu

    def dip_bound(self, z):
        """Cheap upper bound of :func:`brake_dip`: the least of the path bound,
        sum_k |z_k| sup |p_k| and the partial-sum bound (the displacement is a sub-convex
        combination of the partial sums of k! b_k, so it never falls below the lowest)."""
        partial = np.cumsum(np.stack(_brake_coefficients(z, self.omega), -1) * _FACT, -1)
        return np.minimum(np.minimum(self.path_bound(z), np.abs(z) @ self.disp_gain),
                          -np.minimum(partial.min(-1), 0.0) / self.omega)


@functools.lru_cache(maxsize=16)
def brake_design(omega, period, rejoin_rate, nu_ratio=1.0 / 3.0):
    """The :class:`BrakeDesign` for brake poles ``omega`` (1/s), tick ``period`` (s) and the
    re-joining chain's poles ``rejoin_rate`` (1/s); ``nu = nu_ratio omega`` minimises the path
    bound against the true stopping path (about 1.34 x at cruise)."""
    Ay, A, _ = brake_matrices(omega)
    P, nu = lyapunov_P(Ay, nu_ratio * omega)
    phi_brake = scipy.linalg.expm(A * period)
    Ad = companion([-rejoin_rate] * 5)
    augmented = np.zeros((6, 6))
    augmented[:5, :5] = Ad
    augmented[4, 5] = 1.0
    E = scipy.linalg.expm(augmented * period)
    # impulse-response peaks, sampled finely and inflated by 1 %: only pre-tests use them
    dt = 1.0 / (256.0 * omega)
    step = scipy.linalg.expm(A * dt)
    xs = np.vstack([np.zeros((1, 4)), np.eye(4)])  # columns: the unit states e_k
    disp_gain, acc_gain = np.zeros(4), np.abs(xs[2]).copy()
    for _ in range(int(40.0 / (omega * dt))):
        xs = step @ xs
        disp_gain = np.maximum(disp_gain, np.abs(xs[0]))
        acc_gain = np.maximum(acc_gain, np.abs(xs[2]))
    return BrakeDesign(float(omega), phi_brake, E[:5, :5], E[:5, 5].copy(), -Ad[-1].copy(), P, nu,
                       1.01 * disp_gain + 1e-12, 1.01 * acc_gain + 1e-12)


def _quadratic(P, y):
    if y.shape[-1] == 4:
        return ((y @ P) * y).sum(-1)
    # (..., 4, d) -> rows (..., d, 4) as one (M, 4) matrix: one product, where a stack of
    # (d, 4) products would be M / d small ones (3.5x slower at 5000 quads)
    rows = np.swapaxes(y, -1, -2).reshape(-1, 4)
    return ((rows @ P) * rows).reshape(*y.shape[:-2], -1).sum(-1)


def real_cubic_roots(c3, c2, c1, c0):
    """Real roots of c3 t^3 + c2 t^2 + c1 t + c0 (vectorized): (M, 3) with NaN for missing
    ones.  Real Cardano (one real root) / trigonometric form (three), the quadratic formula
    where c3 is negligible, then two Newton steps."""
    M = c0.shape[0]
    out = np.full((M, 3), np.nan)
    scale = np.maximum(np.maximum(np.abs(c3), np.abs(c2)), np.maximum(np.abs(c1), np.abs(c0))) + 1e-300
    cubic = np.abs(c3) > 1e-9 * scale
    if cubic.any():
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            inv = 1.0 / c3[cubic]
            a, b, c = c2[cubic] * inv, c1[cubic] * inv, c0[cubic] * inv
            p = b - a * a / 3.0
            q = 2.0 * a ** 3 / 27.0 - a * b / 3.0 + c
            disc = 0.25 * q * q + p ** 3 / 27.0
            sq = np.sqrt(np.maximum(disc, 0.0))
            one = np.cbrt(-0.5 * q + sq) + np.cbrt(-0.5 * q - sq)
            pn = np.minimum(p, -1e-300)
            r = 2.0 * np.sqrt(-pn / 3.0)
            phi = np.arccos(np.clip(1.5 * q / pn * np.sqrt(-3.0 / pn), -1.0, 1.0)) / 3.0
            three = r[:, None] * np.cos(phi[:, None] - 2.0 * np.pi * np.arange(3) / 3.0)
            single = np.stack([one, np.full_like(one, np.nan), np.full_like(one, np.nan)], 1)
            roots = np.where((disc > 0)[:, None], single, three)
            out[cubic] = roots - a[:, None] / 3.0
    quad = ~cubic & (np.abs(c2) > 1e-9 * scale)
    if quad.any():
        a, b, c = c2[quad], c1[quad], c0[quad]
        disc = b * b - 4 * a * c
        sq = np.sqrt(np.maximum(disc, 0.0))
        ok = disc >= 0
        qq = -0.5 * (b + np.copysign(sq, b))
        r1 = np.where(ok, qq / a, np.nan)
        r2 = np.where(ok & (qq != 0), c / np.where(qq == 0, 1.0, qq), np.nan)
        out[quad, 0], out[quad, 1] = r1, r2
    lin = ~cubic & ~quad & (np.abs(c1) > 1e-9 * scale)
    if lin.any():
        out[lin, 0] = -c0[lin] / c1[lin]
    C3, C2, C1, C0 = c3[:, None], c2[:, None], c1[:, None], c0[:, None]
    with np.errstate(invalid="ignore"):
        for _ in range(2):                                  # Newton polish
            f = ((C3 * out + C2) * out + C1) * out + C0
            df = (3 * C3 * out + 2 * C2) * out + C1
            out = out - np.where(np.abs(df) > 1e-300, f / np.where(df == 0, 1.0, df), 0.0)
    return out


def brake_dip(zy, omega):
    """Exact worst future decrease W >= 0 of the position of the 1-D brake from zy (M, 4) =
    (v, a, j, s): W = -min(0, min_{t >= 0} (p(t) - p(0))).

    The brake's velocity is v(t) = e^{-tau} (b0 + b1 tau + b2 tau^2 + b3 tau^3), tau = omega t,
    and p(tau) - p(0) = sum_k b_k k! (1 - e^{-tau} sum_{m<=k} tau^m / m!) / omega; its minimum
    over [0, inf) is at 0, at inf, or at a positive real root of the cubic."""
    b0, b1, b2, b3 = _brake_coefficients(zy, omega)
    v = b0
    b = np.stack([b0, b1, b2, b3], 1)                    # (M, 4)

    def disp(tau):                                        # tau (M, k) -> (M, k)
        e = np.exp(-tau)
        partial = np.ones_like(tau)
        term = np.ones_like(tau)
        total = np.zeros_like(tau)
        for k in range(4):
            if k:
                term = term * tau / k
                partial = partial + term
            total += b[:, k:k + 1] * _FACT[k] * (1.0 - e * partial)
        return total / omega

    roots = real_cubic_roots(b3, b2, b1, b0)
    roots = np.where(np.isfinite(roots) & (roots > 0), roots, 0.0)
    cand = np.concatenate([disp(roots), (b @ _FACT)[:, None] / omega, np.zeros((len(v), 1))], 1)
    return -np.minimum(cand.min(1), 0.0)


def _brake_coefficients(zy, omega):
    v, a, j, s = zy[..., 0], zy[..., 1], zy[..., 2], zy[..., 3]
    b0 = v
    b1 = a / omega + b0
    b2 = 0.5 * (j / omega ** 2 + 2.0 * b1 - b0)
    b3 = (s / omega ** 3 + 6.0 * b2 - 3.0 * b1 + b0) / 6.0
    return b0, b1, b2, b3


def brake_accel_range(zy, omega):
    """Exact (max, min) over t >= 0 of the acceleration of the 1-D brake from zy (M, 4).

    a(t) = omega e^{-tau} Q(tau), Q = P' - P (P the velocity cubic of brake_dip); the extrema
    are at tau = 0, tau -> inf (a -> 0) and the positive real roots of Q' - Q (a cubic)."""
    b0, b1, b2, b3 = _brake_coefficients(zy, omega)
    q = np.stack([b1 - b0, 2 * b2 - b1, 3 * b3 - b2, -b3], 1)         # Q coefficients, tau^0..3
    roots = real_cubic_roots(b3, b2 - 6 * b3, b1 - 4 * b2 + 6 * b3, b0 - 2 * b1 + 2 * b2)
    roots = np.where(np.isfinite(roots) & (roots > 0), roots, 0.0)
    Q = ((q[:, 3:4] * roots + q[:, 2:3]) * roots + q[:, 1:2]) * roots + q[:, 0:1]
    vals = omega * np.exp(-roots) * Q
    vals = np.concatenate([vals, zy[:, 1:2], np.zeros((len(b0), 1))], 1)
    return vals.max(1), vals.min(1)
