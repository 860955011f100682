"""The re-joining chain's detour (drake_vrb.safety.rejoin): after a contact, what points into the
constraint has its normal part turned into the tangent plane (that part's length kept), in the
vector's own tangential sense (exact ties: counter-clockwise round a cylinder); what points away
is left alone; every contact of a quad is applied."""

import numpy as np
import pytest

from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.safety.filter import SafetyParams, safety_constants
from drake_vrb.safety.rejoin import detour, free_candidate
from drake_vrb.safety.step import initial_memory

N = np.array([[1.0, 0.0, 0.0]])            # a contact normal pointing at the quad (+x)


def test_what_points_into_a_constraint_turns_tangential():
    pull = np.array([[-2.0, 0.5, 0.0]])     # into the constraint, with a +y sense of its own
    away = np.array([[0.5, -0.3, 0.2]])     # away from it, if only a little
    turned, kept = detour(pull, away, np.array([0]), N)
    np.testing.assert_allclose(turned, [[0.0, 0.5 + 2.0, 0.0]], atol=1e-12)
    np.testing.assert_array_equal(kept, away)


def test_an_exact_tie_turns_counter_clockwise():
    """Straight into the constraint, or within 1e-3 of its length of that: turned along z x n
    (counter-clockwise round a cylinder), whatever tangential sense of its own it has."""
    turned, _ = detour(np.array([[-1.5, 0.0, 0.0]]), np.zeros((1, 3)), np.array([0]), N)
    np.testing.assert_allclose(turned, [[0.0, 1.5, 0.0]], atol=1e-12)
    turned, _ = detour(np.array([[-10.0, -5e-3, 0.0]]), np.zeros((1, 3)), np.array([0]), N)
    np.testing.assert_allclose(turned, [[0.0, 10.0 - 5e-3, 0.0]], atol=1e-12)
    turned, _ = detour(np.array([[0.0, -1.5, 0.0]]), np.zeros((1, 3)), np.array([0]), np.array([[0.0, 1.0, 0.0]]))
    np.testing.assert_allclose(turned, [[-1.5, 0.0, 0.0]], atol=1e-12)


def test_every_contact_of_a_quad_is_applied_in_turn():
    """Two contacts of quad 1 (normals +x, then +y): its pull is turned off the first, then off
    the second; quad 0, with no contact, keeps its pull."""
    pull = np.array([[-1.0, -1.0, 0.0], [-1.0, -2.0, 0.0]])
    turned, _ = detour(pull, np.zeros((2, 3)), np.array([1, 1]), np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]))
    np.testing.assert_array_equal(turned[0], pull[0])
    # off +x: (0, -2 - 1, 0); then off +y: straight into it, a tie: along z x (+y) = -x
    np.testing.assert_allclose(turned[1], [-3.0, 0.0, 0.0], atol=1e-12)


def test_after_a_contact_the_free_candidate_pulls_round_the_constraint():
    """A reference held 1.02 m from its nominal, behind a contact: the offset it chases is
    rejoin_error from it toward the nominal, turned round the contact (not into it, not
    dropped)."""
    c = safety_constants(SafetyParams(), QuadrotorParams(), 0.6, 1.0 / 64.0)
    nominal = np.zeros((1, 5, 3))
    x_prev = nominal.copy()
    x_prev[0, 0] = [-1.0, 0.2, 0.0]
    memory = initial_memory(1)
    memory["contact_owner"], memory["contact_normal"] = np.array([0]), np.array([[-1.0, 0.0, 0.0]])
    _, q = free_candidate(x_prev, nominal, nominal, memory, c)
    toward = c.rejoin_error * np.array([1.0, -0.2]) / np.hypot(1.0, 0.2)      # (into the contact: +x)
    np.testing.assert_allclose(q[0] - x_prev[0, 0], [0.0, toward[1] - toward[0], 0.0], atol=1e-12)


def test_a_small_offset_shrinks_at_q_rate():
    """A reference 1 m behind its nominal (at rest, nothing near) is shown rejoin_error of it:
    the rest, 0.5 m, is the virtual offset, which shrinks at min(q_rate |q|, rejoin_speed) --
    at the default q_rate of 1/s, q_rate |q| < rejoin_speed throughout, so the gap dies out as
    e^(-q_rate t). Checked from 6 s to 8 s to 2 %: by then the chain's own modes (poles at
    rejoin_rate = 3 q_rate) have decayed below 1 % of the offset's mode."""
    h = 1.0 / 64.0
    c = safety_constants(SafetyParams(), QuadrotorParams(), 0.6, h)
    nominal = np.zeros((1, 5, 3))
    x, memory, gaps = nominal.copy(), initial_memory(1), []
    x[0, 0, 0] = -1.0
    for _ in range(int(8.0 / h)):
        x, memory["q"] = free_candidate(x, nominal, nominal, memory, c)
        gaps.append(np.linalg.norm(x[0, 0]))
    rate = np.log(gaps[int(6.0 / h) - 1] / gaps[-1]) / 2.0
    assert rate == pytest.approx(1.0, rel=0.02)      # q_rate: 1/s
