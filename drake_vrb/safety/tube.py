"""The tracking tube: how far a flown quad can be from its reference in a given world.

The safety layer certifies references; a flown quad is off its reference by its tracking error
``e = p - r``. If every ``|e_i| <= rho`` (the tube), references kept ``2 R + 2 rho`` apart and
``R + rho`` off every obstacle keep the flown bodies (radius R) apart and off the obstacles --
an input-to-state view of safety (Kolathaya and Ames, "Input-to-State Safety With Control
Barrier Functions", L-CSS 2019), with the estimate's error inflating each keep-out as
localization uncertainty does in buffered Voronoi cells (Zhu and Alonso-Mora, B-UAVC).

**The loop, exactly.** The SE(3) controller commands, on each world axis, the acceleration
``a_cmd = r'' - kp (p^ - r) - kv (v^ - r')`` from the estimate ``p^ = p + eps``, ``v^ = v +
eps_v``. Whatever else happens -- drag and wind, the quads' true mass and rotors, downwash, the
attitude loop's and the motors' lag, the controller's sample hold -- is the *disturbance*
``d = (e'_(k+1) - e'_k) / h - a_cmd-error`` the monitor measures (``monitoring.tube``). Per
axis and control tick h, ``[e, e']`` then obeys the sampled double integrator

    e'_(k+1) = e'_k + h u_k,   e_(k+1) = e_k + h e'_k + h^2 / 2 u_k,
    u_k = -kp (e_k + eps_k) - kv (e'_k + eps_v,k) + d_k,

and ``e = sum_k g_k u_(t-k)`` with g the loop's impulse response. A disturbance is bounded
twice: every sample by ``d_peak`` and every average over a WINDOW (0.25 s) by ``d_mean`` --
short spikes (the attitude loop's answer to a noisy command, a gust's edge) average out, a
steady push (drag, a heavier quad) does not. Summing by parts, ``e = sum_m (g_(m-1) - g_m)
S_m`` with ``S_m`` the sum of the last m samples, ``|S_m| <= (m - r) d_mean + r d_peak`` (r
the samples beyond whole windows), so ``|e| <= G_peak d_peak + G_mean d_mean``
(:func:`disturbance_gains`) for ANY disturbance within the bounds, exactly. A slow estimate
error adds its bound times the l1 norm of the loop's response to it (:func:`peak_gain`), and
white noise a few standard deviations of its response (:func:`noise_rms`, a Lyapunov equation).

**The bounds.** ``d_peak``, ``d_mean`` ``(horizontal, vertical)`` m/s^2 are figures of the world
(``environment.disturbance``, named per preset); ``eps_bar`` comes from the estimate's
figures: FOUR standard deviations of its drifts per axis (each quad's own and, to obstacles
only, the one all quads share, which the gap between two quads does not see), plus the age of
a held fix times the speed bound (the brake's certifiable speeds); its white noises add four
standard deviations of the loop's response. In the ideal world every bound is 0 and so is the
tube. The guarantee holds while the disturbance and the estimate's error stay within their
bounds; a run reports how close they came (``monitoring.tube``).
"""

import dataclasses
import math

import numpy as np
from scipy.linalg import solve_discrete_lyapunov

from drake_vrb.safety.filter import BRAKE_PEAK

SIGMAS = 4.0  # a random error's bound: this many standard deviations
WINDOW = 0.25  # s over which the disturbance's mean is bounded
HORIZON = 60.0  # s of impulse response summed (the slowest pole of the loop decays within a few)


def axis_loop(kp, kv, period):
    """``(A (2, 2), B (2, 1))`` of one axis's sampled error loop ``[e, e']`` (module
    docstring), input ``u`` added to the commanded acceleration."""
    h = float(period)
    A0 = np.array([[1.0, h], [0.0, 1.0]])
    B = np.array([[0.5 * h * h], [h]])
    return A0 - B @ np.array([[kp, kv]]), B


def _impulse(A, B, period):
    """``(steps, 2, 1)`` impulse response ``A^k B`` over HORIZON s (by A's eigenvalues: one
    vectorized power instead of a loop of matrix products)."""
    steps = int(math.ceil(HORIZON / period))
    eigenvalues, V = np.linalg.eig(A)
    if np.linalg.cond(V) > 1e6:    # (nearly) repeated eigenvalues: step by step
        out = np.empty((steps,) + B.shape)
        out[0] = B
        for k in range(1, steps):
            out[k] = A @ out[k - 1]
        return out
    weights = np.linalg.solve(V, B)                       # (2, 1)
    powers = eigenvalues[None, :] ** np.arange(steps)[:, None]   # (steps, 2)
    return np.real(np.einsum("ij,kj,jl->kil", V, powers, weights))


def peak_gain(A, B, period):
    """l1 norm of the impulse response: the largest position error a held input of
    magnitude 1 can ever cause, for one axis's loop ``(A, B)``."""
    return float(np.abs(_impulse(A, B, period)[:, 0, 0]).sum())


def peak_gain_of(loops, axes, period):
    """The l1 gain of a vector of ``axes`` (:func:`peak_gain` combined as in :func:`_channel`)."""
    return _channel([peak_gain(*loop, period) for loop in loops], axes)


def _channel(gains, axes):
    """Combine per-axis gains into one for a vector of ``axes``: the same loop on every axis
    acts on the vector's norm; different loops bound it by the root sum of squares."""
    values = [gains[j] for j in axes]
    return values[0] if len(set(values)) == 1 else math.sqrt(sum(v * v for v in values))


def disturbance_gains(A, B, period, window=WINDOW):
    """``(G_peak, G_mean)``: ``|e| <= G_peak d_peak + G_mean d_mean`` for a disturbance whose
    samples are within ``d_peak`` and whose averages over ``window`` s within ``d_mean``
    (module docstring), for one axis's loop ``(A, B)``."""
    g = _impulse(A, B, period)[:, 0, 0]
    steps = np.abs(np.diff(np.concatenate([g, [0.0]])))    # |g_(m-1) - g_m|, m = 1..
    m = np.arange(1, g.size + 1)
    ticks = max(1, int(round(window / period)))
    beyond = np.where(m < ticks, m, m % ticks)
    return float(np.sum(steps * beyond)), float(np.sum(steps * (m - beyond)))


def noise_rms(A, B, sigma, hold_ticks=1):
    """Standard deviation (at its worst phase) of the position error driven by white noise of
    standard deviation ``sigma`` through ``B``, each draw held ``hold_ticks`` ticks."""
    if sigma == 0.0:
        return 0.0
    steps = [np.zeros_like(B)]
    for _ in range(hold_ticks):   # sum_{i<m} A^i B: m ticks into a draw
        steps.append(A @ steps[-1] + B)
    lifted = np.linalg.matrix_power(A, hold_ticks)
    P = solve_discrete_lyapunov(lifted, sigma ** 2 * steps[-1] @ steps[-1].T)
    worst, power = 0.0, np.eye(2)
    for m in range(1, hold_ticks + 1):   # m ticks into a draw: the draws before, decayed m ticks, and this one
        power = A @ power
        cov = power @ P @ power.T + sigma ** 2 * steps[m] @ steps[m].T
        worst = max(worst, float(cov[0, 0]))
    return math.sqrt(worst)


def speed_bounds(safety, params):
    """``(horizontal, vertical)`` m/s: the fastest a reference the layer certifies moves (it
    brakes from these speeds inside its acceleration box)."""
    horizontal, up, down = safety.acceleration_box(params)
    return horizontal / (BRAKE_PEAK * safety.brake_rate), min(up, down) / (BRAKE_PEAK * safety.brake_rate)


@dataclasses.dataclass(frozen=True)
class Tube:
    """A tracking tube (module docstring).

    Attributes:
        pair, obstacle: m, the radii between quads and to obstacles (3-D).
        axes: ``{"pair", "obstacle"} -> (horizontal, vertical)`` m, the radii's parts.
        terms: name -> m, the pair radius's parts (3-D norms of their per-axis bounds).
        disturbance: ``{"peak", "mean"} -> (horizontal, vertical)`` m/s^2, the bounds assumed.
        estimate: ``{"pair", "obstacle"} -> (horizontal, vertical)`` m, the estimate's slow-error
            bounds.
        separation, margin: m, what the layer keeps between references (the larger of the
            formations' safety diameter and ``2 R + 2 pair``) and from a reference to an
            obstacle (``R + max(obstacle_margin, obstacle)``).
    """

    pair: float
    obstacle: float
    axes: dict
    terms: dict
    disturbance: tuple
    estimate: dict
    separation: float
    margin: float

    def describe(self):
        """One line: the radii and their parts."""
        parts = ", ".join(f"{name} {value * 100:.1f}" for name, value in self.terms.items() if value > 5e-4)
        return (f"tracking tube {self.pair * 100:.1f} cm between quads"
                + (f" ({parts} cm)" if parts else "") + f", {self.obstacle * 100:.1f} cm to obstacles")


def estimate_bounds(env, control_period, speeds):
    """``(slow {"pair", "obstacle"} -> (horizontal, vertical) m, white position sigma (3,),
    fix ticks, white velocity sigma (3,))``: bounds of the estimate's slow error (between quads
    and to obstacles; module docstring) and its white noises, of a resolved
    ``EnvironmentConfig`` ``env``, the control period (s) and the references' ``speeds``."""
    p, o = env.sensing.position, env.sensing.onboard
    fix_ticks = max(1, int(round(p.period / control_period)))
    age = 0.0 if p.predicted else (round(p.latency / control_period) + fix_ticks - 1) * control_period

    def slow(*drifts):
        sigma = np.sqrt(sum(np.square(np.asarray(d, dtype=float)) for d in drifts))
        return (SIGMAS * math.hypot(sigma[0], sigma[1]) + age * speeds[0], SIGMAS * sigma[2] + age * speeds[1])
    return ({"pair": slow(p.drift), "obstacle": slow(p.drift, p.common_drift)}, np.asarray(p.noise, dtype=float),
            fix_ticks, np.asarray(o.velocity_noise, dtype=float))


def tracking_tube(env, gains, safety, params, control_period, diameter):
    """The :class:`Tube` of a resolved ``EnvironmentConfig`` ``env`` (its ``disturbance`` and
    sensing figures) for ControllerGains ``gains``, SafetyParams ``safety``, QuadrotorParams
    ``params``, the control period (s) and the formations' safety ``diameter`` (m)."""
    slow, fix_noise, fix_ticks, velocity_noise = estimate_bounds(env, control_period, speed_bounds(safety, params))
    loops = [axis_loop(kp, kv, control_period) for kp, kv in zip(gains.kp, gains.kv)]
    per_axis = [(*disturbance_gains(A, B, control_period), kp * peak_gain(A, B, control_period),
                 math.hypot(noise_rms(A, kp * B, fix_noise[j], fix_ticks), noise_rms(A, kv * B, velocity_noise[j])))
                for j, ((A, B), kp, kv) in enumerate(zip(loops, gains.kp, gains.kv))]
    peak, mean = env.disturbance.peak, env.disturbance.mean
    radii, terms = {"pair": [], "obstacle": []}, {"disturbance": [], "estimate": [], "noise": []}
    for c, axes in enumerate(((0, 1), (2,))):   # horizontal, vertical
        g_peak, g_mean, follow = (_channel([a[k] for a in per_axis], axes) for k in range(3))
        noise = SIGMAS * math.sqrt(sum(per_axis[j][3] ** 2 for j in axes))
        push = min(g_peak * peak[c] + g_mean * mean[c], peak_gain_of(loops, axes, control_period) * peak[c])
        terms["disturbance"].append(push)
        terms["estimate"].append(follow * slow["pair"][c])
        terms["noise"].append(noise)
        for name in radii:
            radii[name].append(push + follow * slow[name][c] + noise)
    pair, obstacle = (math.hypot(*radii[name]) for name in ("pair", "obstacle"))
    return Tube(pair, obstacle, radii, {name: math.hypot(*value) for name, value in terms.items()},
                {"peak": tuple(peak), "mean": tuple(mean)}, slow,
                max(float(diameter), 2.0 * params.radius + 2.0 * pair),
                params.radius + max(safety.obstacle_margin, obstacle))
