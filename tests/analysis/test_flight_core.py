"""The flight core's Drake linearization against today's hover linearization and against
differences of the real (compiled) controller and plant; the sampled-data and latency margins."""

import numpy as np
import pytest
from scipy.linalg import expm

from drake_vrb.analysis.flight_core import continuous_loop, loop_quality, margins, quad_loop, sampled_loop
from drake_vrb.math.layouts import DEFAULT_PERIOD
from drake_vrb.quadrotor.controller import controller_step_compiled
from drake_vrb.quadrotor.limits import max_stable_control_period
from drake_vrb.quadrotor.linearization import closed_loop_eigenvalues, sampled_closed_loop_eigenvalues
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.quadrotor.plant import hover_state, rk4_step, rk4_step_compiled
from drake_vrb.quadrotor.se3 import ControllerGains

PARAMS, GAINS = QuadrotorParams.drake_default(), ControllerGains()


def hover(yaw=0.3):
    state = hover_state([[1.0, -2.0, 3.0]], [yaw])[0]
    flat = np.zeros(20)
    flat[:4] = [1.0, -2.0, 3.0, yaw]
    return state, flat


def test_hover_modes_agree_with_the_quadrotor_linearization():
    """At hover the RK4 step of the linearized plant is its exact zero-order hold (the open-loop
    A is nilpotent, RK4 integrates it exactly), so the one-step eigenvalues equal
    ``sampled_closed_loop_eigenvalues`` to round-off, and tend to exp(lambda h) of the continuous
    loop as h shrinks (O(h) relative)."""
    state, flat = hover()
    for period in (DEFAULT_PERIOD, 1.0 / 64):
        A, _, drift = quad_loop(PARAMS, GAINS, period, state, flat)
        assert np.abs(drift).max() < 1e-12  # an equilibrium
        z = np.sort_complex(np.linalg.eigvals(A))
        reference = np.sort_complex(sampled_closed_loop_eigenvalues(period, PARAMS, GAINS, state[:3], state[5]))
        assert np.abs(z - reference).max() < 1e-9
    A, _, _ = quad_loop(PARAMS, GAINS, 1.0 / 8192, state, flat)
    lam = np.log(np.linalg.eigvals(A).astype(complex)) * 8192
    continuous = closed_loop_eigenvalues(PARAMS, GAINS, state[:3], state[5])
    nearest = np.abs(continuous[:, None] - lam[None]).min(axis=1)
    # O(|lambda| h) = 0.4 %, except the yaw pair: nearly critically damped (kw^2 ~ 4 kR), a nearly
    # defective pair whose split moves by O(sqrt(h))
    assert np.all(nearest < 0.05 * np.abs(continuous))


def test_quad_loop_matches_the_compiled_stage_while_cruising_and_turning():
    """A (12 x 12) and B (reference and force) against central differences of the compiled
    controller and RK4 step (the code the simulation runs), at a tilted, moving, turning
    reference: to 1e-6 of the largest entry."""
    period = DEFAULT_PERIOD
    state = hover_state([[0.0, 0.0, 2.0]], [0.4])[0]
    state[[3, 4, 6, 7, 11]] = [0.05, -0.08, 0.9, 0.2, 0.3]
    flat = np.zeros(20)
    flat[:4] = [0.01, -0.02, 2.0, 0.41]
    flat[4:8] = [0.9, 0.2, 0.0, 0.3]
    flat[8:11] = [-0.5, 0.3, 0.1]
    A, B, _ = quad_loop(PARAMS, GAINS, period, state, flat)

    def step(x, r, f=None):
        u, _, _ = controller_step_compiled(r[None], x[None], PARAMS, GAINS)
        if f is not None:  # the compiled step has no external force
            return rk4_step(x[None], u, PARAMS, period, f[None]).reshape(-1)
        return rk4_step_compiled(x[None], u, PARAMS, period).reshape(-1)

    h = 1e-6
    numeric_A = np.column_stack([(step(state + h * e, flat) - step(state - h * e, flat)) / (2 * h) for e in np.eye(12)])
    numeric_B = np.column_stack([(step(state, flat + h * e) - step(state, flat - h * e)) / (2 * h) for e in np.eye(20)]
                                + [(step(state, flat, h * e) - step(state, flat, -h * e)) / (2 * h) for e in np.eye(3)])
    assert np.abs(A - numeric_A).max() < 1e-6 * np.abs(numeric_A).max()
    assert np.abs(B - numeric_B).max() < 1e-6 * np.abs(numeric_B).max()


def test_sampled_loop_and_delays():
    """Without delay the loop is today's sampled hover loop; a delay of whole periods equals the
    loop closed on the state d steps old; the period limit is limits.max_stable_control_period."""
    state, flat = hover()
    A, B, K = continuous_loop(PARAMS, GAINS, state, flat)
    h = DEFAULT_PERIOD
    z = np.sort_complex(np.linalg.eigvals(sampled_loop(A, B, K, h)))
    reference = sampled_closed_loop_eigenvalues(h, PARAMS, GAINS, state[:3], state[5])
    assert np.abs(z[np.abs(z) > 1e-9] - np.sort_complex(reference)).max() < 1e-9  # (plus the register's 0)
    # one whole period late: x+ = Phi x + Gamma u_{k-1}, u_k = K x_k
    block = np.zeros((16, 16))
    block[:12, :12], block[:12, 12:] = A, B
    phi = expm(block * h)
    explicit = np.block([[phi[:12, :12], phi[:12, 12:]], [K, np.zeros((4, 4))]])
    late = np.sort_complex(np.linalg.eigvals(sampled_loop(A, B, K, h, delay=h)))
    big = np.abs(late) > 1e-9
    assert np.abs(late[big] - np.sort_complex(np.linalg.eigvals(explicit))[np.abs(np.sort_complex(
        np.linalg.eigvals(explicit))) > 1e-9]).max() < 1e-9
    limits = margins(A, B, K, h, 0.5)
    assert limits["period_stable"] == pytest.approx(max_stable_control_period(PARAMS, GAINS), rel=2e-3)
    assert loop_quality(A, B, K, 1.01 * limits["period_stable"])[0] > 1.0
    assert loop_quality(A, B, K, h, 1.01 * limits["delay_stable"])[0] > 1.0
    assert loop_quality(A, B, K, h, 0.99 * limits["delay_stable"])[0] < 1.0
    assert 0 < limits["delay_damped"] < limits["delay_stable"] and limits["period_damped"] < limits["period_stable"]
