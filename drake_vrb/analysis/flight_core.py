"""The flight core (FlatnessController + SwarmQuadrotorPlant) linearized by Drake, quad by quad.

The swarm's controller and plant are N independent copies (each quad's command reads only its
own state and reference), so the model is block diagonal: for every quad a one-quad closed loop

    [flat reference (20), external force (3)] -> FlatnessController(1) -> SwarmQuadrotorPlant(1,
    time_step = control period) -> state (12), fed back to the controller

is built and linearized by Drake's ``FirstOrderTaylorApproximation`` (AutoDiffXd through the
controller and the RK4 step, at the quad's own state and reference; the simulation runs their
compiled twins, which agree to round-off). Quads with the same state and reference up to a
translation share one linearization (the loop is translation invariant), so a hovering or
cruising formation costs one. With the planning period a multiple m of the control period the
model is lifted over the m steps with the reference held, as the diagram holds it.

The margins take the continuous plant (Drake ``Linearize`` of the one-quad plant) and the
controller's state gain, sampled exactly with a zero-order hold at a period h and with the command
applied a latency tau late (sensing, estimation, a link): largest h and tau with every eigenvalue
inside the unit circle, and with every mode's damping at least a threshold.
"""

import math

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Demultiplexer, FirstOrderTaylorApproximation

from drake_vrb.analysis.stage_models import StageModel
from drake_vrb.math.layouts import FLAT_SIZE, STATE_SIZE
from drake_vrb.quadrotor.controller import FlatnessController
from drake_vrb.quadrotor.plant import SwarmQuadrotorPlant

STATE_NAMES = ("x", "y", "z", "roll", "pitch", "yaw", "xdot", "ydot", "zdot", "rolldot", "pitchdot", "yawdot")
TRANSLATION = (0, 1, 2, 6, 7, 8)


def _loop_diagram(params, gains, time_step):
    builder = DiagramBuilder()
    controller = builder.AddNamedSystem("controller", FlatnessController(1, params, gains))
    plant = builder.AddNamedSystem("plant", SwarmQuadrotorPlant(1, params, time_step=time_step))
    split = builder.AddSystem(Demultiplexer([FLAT_SIZE, 3]))
    builder.ExportInput(split.get_input_port(0), "flat_reference_and_force")
    builder.Connect(split.get_output_port(0), controller.get_flat_reference_input_port())
    builder.Connect(split.get_output_port(1), plant.get_external_force_input_port())
    builder.Connect(plant.get_state_output_port(), controller.get_state_input_port())
    builder.Connect(controller.get_rotor_thrusts_output_port(), plant.get_rotor_thrusts_input_port())
    builder.ExportOutput(plant.get_state_output_port(), "state")
    return builder.Build(), plant


def quad_loop(params, gains, time_step, state, flat):
    """One quad's closed loop at ``state`` (12,) and ``flat`` (20,), one control step:
    ``(A (12, 12), B (12, 23), drift (12,))``, B's columns the reference then the force."""
    diagram, plant = _loop_diagram(params, gains, time_step)
    context = diagram.CreateDefaultContext()
    plant.set_swarm_state(plant.GetMyMutableContextFromRoot(context), np.asarray(state)[None])
    diagram.get_input_port(0).FixValue(context, np.concatenate([flat, np.zeros(3)]))
    affine = FirstOrderTaylorApproximation(diagram, context)
    drift = affine.A() @ state + affine.B() @ np.concatenate([flat, np.zeros(3)]) + affine.f0() - state
    return affine.A(), affine.B(), drift


def _translation_key(state, flat):
    shifted_state, shifted_flat = np.array(state, dtype=float), np.array(flat, dtype=float)
    shifted_flat[:3] -= shifted_state[:3]
    shifted_state[:3] = 0.0
    return np.round(np.concatenate([shifted_state, shifted_flat]), 12).tobytes()


def lift(A, B, steps):
    """``(A^m, sum_{j<m} A^j B)``: m steps with the input held."""
    A_m, B_m = np.eye(A.shape[0]), np.zeros(B.shape)
    for _ in range(steps):
        B_m = A @ B_m + B
        A_m = A @ A_m
    return A_m, B_m


def flight_core_model(name, controller, plant, root_context, period):
    """StageModel of the controller and plant together (module docstring), over ``period`` s.

    Inputs ``flat_reference`` (20N) and ``external_force`` (3N, world frame, N); output ``state``.
    Raises ValueError when the period is not a whole number of plant steps.
    """
    n = plant.num_quads
    steps = period / plant.time_step
    if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
        raise ValueError(f"flight core: the analysis period {period:g} s is not a whole number of control "
                         f"periods ({plant.time_step:g} s)")
    states = plant.swarm_state(plant.GetMyContextFromRoot(root_context))
    flats = np.array(controller.get_flat_reference_input_port().Eval(
        controller.GetMyContextFromRoot(root_context))).reshape(n, FLAT_SIZE)
    cache, blocks, drift = {}, [], []
    for i in range(n):
        key = _translation_key(states[i], flats[i])
        if key not in cache:
            A, B, step_drift = quad_loop(plant.params, controller.gains, plant.time_step, states[i], flats[i])
            A_m, B_m = lift(A, B, int(round(steps)))
            cache[key] = (A_m, B_m, step_drift)
        blocks.append(cache[key])
        # the drift of a lifted cruise is m steps of the one-step drift (translation invariance)
        drift.append(cache[key][2] * round(steps))
    A = sp.block_diag([b[0] for b in blocks], format="csr")
    B = {"flat_reference": sp.block_diag([b[1][:, :FLAT_SIZE] for b in blocks], format="csr"),
         "external_force": sp.block_diag([b[1][:, FLAT_SIZE:] for b in blocks], format="csr")}
    labels = [("translation" if k in TRANSLATION else "attitude", i, STATE_NAMES[k])
              for i in range(n) for k in range(STATE_SIZE)]
    return StageModel(name, f"Drake FirstOrderTaylorApproximation, one-quad loops ({len(cache)} distinct)",
                      A, B, {"state": sp.identity(STATE_SIZE * n, format="csr")}, {}, states.reshape(-1),
                      np.concatenate(drift), labels, inputs={"external_force": 3 * n},
                      dropped={f"{name}: rotor-saturation and weak-thrust counters": 2 * n})


# ---- sampled-data and latency margins ------------------------------------------------------

def continuous_loop(params, gains, state, flat):
    """``(A (12, 12), B (12, 4), K (4, 12))``: the continuous one-quad plant at ``state`` with
    the rotor input the controller gives there, and the controller's state gain (Drake)."""
    controller = FlatnessController(1, params, gains)
    c_context = controller.CreateDefaultContext()
    controller.get_flat_reference_input_port().FixValue(c_context, flat)
    controller.get_state_input_port().FixValue(c_context, state)
    command = np.array(controller.get_rotor_thrusts_output_port().Eval(c_context))
    gain = FirstOrderTaylorApproximation(controller, c_context,
                                         input_port_index=controller.get_state_input_port().get_index()).D()
    plant = SwarmQuadrotorPlant(1, params)
    p_context = plant.CreateDefaultContext()
    plant.set_swarm_state(p_context, np.asarray(state)[None])
    plant.get_rotor_thrusts_input_port().FixValue(p_context, command)
    linear = FirstOrderTaylorApproximation(plant, p_context,
                                           input_port_index=plant.get_rotor_thrusts_input_port().get_index())
    return linear.A(), linear.B(), gain


def _held(A, B, t):
    """``(e^{A t}, int_0^t e^{A s} ds B)`` (Van Loan)."""
    n, m = B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = A, B
    exp = scipy.linalg.expm(block * t)
    return exp[:n, :n], exp[:n, n:]


def sampled_loop(A, B, K, period, delay=0.0):
    """The loop matrix of ``x' = A x + B u`` with ``u = K x`` sampled every ``period`` s and
    applied ``delay`` s late (zero-order hold): state ``[x_k, u_{k-1}, .., u_{k-d-1}]`` with
    ``d = floor(delay / period)``. Stable iff every eigenvalue is inside the unit circle."""
    n, m = B.shape
    d = int(math.floor(delay / period + 1e-12))
    rest = delay - d * period
    phi, gamma_b = _held(A, B, period - rest)  # the newer command, over the end of the period
    phi_rest, gamma_rest = _held(A, B, rest)
    phi_full = phi @ phi_rest
    gamma_a = phi @ gamma_rest  # the older command, over the first `rest` seconds
    size = n + m * (d + 1)
    M = np.zeros((size, size))
    M[:n, :n] = phi_full
    def slot(s):
        return slice(n + m * s, n + m * (s + 1))  # holds u_{k-1-s}
    M[:n, slot(d)] += gamma_a
    if d == 0:
        M[:n, :n] += gamma_b @ K
    else:
        M[:n, slot(d - 1)] += gamma_b
    M[slot(0), :n] = K
    for s in range(1, d + 1):
        M[slot(s), slot(s - 1)] = np.eye(m)
    return M


def damping(z, period):
    """Damping ratios of discrete eigenvalues ``z`` at ``period``: of lambda = log(z) / period
    (1 for z = 0, a mode gone in one step)."""
    z = np.asarray(z, dtype=complex)
    out = np.ones(z.shape)
    live = np.abs(z) > 1e-300
    lam = np.log(z[live]) / period
    out[live] = -lam.real / np.maximum(np.abs(lam), 1e-300)
    return out


def loop_quality(A, B, K, period, delay=0.0):
    """``(spectral radius, least damping)`` of :func:`sampled_loop`."""
    z = np.linalg.eigvals(sampled_loop(A, B, K, period, delay))
    return float(np.abs(z).max()), float(damping(z, period).min())


def _largest(good, start, limit, tolerance=1e-3):
    """The largest x in [start, limit] with ``good(x)``, scanning up by doubling from ``start``
    (``good(start)`` must hold) and bisecting the first failure to a relative ``tolerance``;
    ``limit`` if nothing up to it fails."""
    low = start
    high = min(2.0 * start, limit) if start > 0 else limit
    while good(high):
        if high >= limit:
            return limit
        low, high = high, min(2.0 * high, limit)
    while high - low > tolerance * max(low, 1e-6):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if good(middle) else (low, middle)
    return low


def margins(A, B, K, period, min_damping, max_period=1.0, max_delay=1.0):
    """Rate and latency limits of one quad's loop (module docstring), in seconds:
    ``{"period_stable", "period_damped", "delay_stable", "delay_damped"}`` plus the loop's
    spectral radius and least damping at ``period`` without delay. A limit is 0 when the
    scenario's own period (for the delays: with no delay) already fails."""
    def stable(h, tau=0.0):
        return loop_quality(A, B, K, h, tau)[0] < 1.0
    def damped(h, tau=0.0):
        return stable(h, tau) and loop_quality(A, B, K, h, tau)[1] >= min_damping
    radius, least = loop_quality(A, B, K, period)
    tiny = period / 64.0
    out = {"spectral_radius": radius, "least_damping": least,
           "period_stable": _largest(stable, tiny, max_period) if stable(tiny) else 0.0,
           "period_damped": _largest(damped, tiny, max_period) if damped(tiny) else 0.0}
    for name, check in (("delay_stable", stable), ("delay_damped", damped)):
        def good(tau, check=check):
            return check(period, tau)
        out[name] = _largest(good, period / 16.0, max_delay) if good(period / 16.0) else 0.0
    return out
