"""The collision check's promises where the shipped cases do not reach: the pruned straight
check with a certificate far from zero, the candidate sweep with one quad far faster than the
rest, and the layered re-check finding a pair that only the layering brings together (both
kernel settings)."""

import numpy as np
import pytest
from scipy.spatial.distance import pdist, squareform

from drake_vrb.formations import separation as S
from drake_vrb.formations.assignment import assign_min_sum
from drake_vrb.formations.transformation import BUMP, SMOOTHSTEP
from drake_vrb.math import compiled


def conflicts(separation):
    return {tuple(p) for p in np.sort(separation.conflicts, axis=1).tolist()}


@pytest.mark.parametrize("seed", range(2))
def test_pruning_with_a_large_certificate_still_finds_the_exact_minimum(seed):
    """straight_pruned needs only that every pair has d0 . d1 >= -tau. For a deliberately poor
    (random) assignment tau is large -- here computed by brute force -- and the pruned check
    must still equal the all-pairs check."""
    rng = np.random.default_rng(seed)
    start = rng.uniform(-5, 5, (80, 3)) * [1, 1, 0.2]
    goal = rng.uniform(-5, 5, (80, 3)) * [1, 1, 0.2]
    d0, d1 = start[:, None] - start[None], goal[:, None] - goal[None]
    tau = max(0.0, -np.einsum("ijk,ijk->ij", d0, d1).min())
    assert tau > 10.0
    for required in (0.6, 1.2):
        want = S.straight_all_pairs(start, goal, required)
        got = S.straight_pruned(start, goal, required, tau)
        assert got.distance == pytest.approx(want.distance, rel=1e-12) and got.pair == want.pair
        assert conflicts(got) == conflicts(want) and len(conflicts(want)) > 0


def straight_coefficients(start, goal):
    """(N, 3, 11) coefficients in u of straight paths from ``start`` to ``goal`` (N, 3)."""
    coeffs = np.zeros((len(start), 3, 11))
    coeffs[..., 0], coeffs[..., 1] = start, goal - start
    return coeffs


@pytest.mark.parametrize("kernels_on", [True, False], ids=["kernel", "numpy"])
def test_the_layered_recheck_finds_a_pair_the_layering_brings_together(kernels_on):
    """Quad 0 crosses under quad 1, 3 m below it: far beyond the base check's threshold (set by
    two quads 0.8 m apart), so the pair is not among the base's candidates. Raising quad 0 by
    2.8 m at mid-move brings them 0.2 m apart: the re-check from the base must find that pair,
    as a full check does, with the same exact minimum."""
    start = np.array([[-2.0, 0.0, 0.0], [0.0, -2.0, 3.0], [10.0, 0.0, 1.0], [10.8, 0.0, 1.0]])
    goal = np.array([[2.0, 0.0, 0.0], [0.0, 2.0, 3.0], [10.0, 1.0, 1.0], [10.8, 1.0, 1.0]])
    coeffs = straight_coefficients(start, goal)
    with compiled.use_kernels(kernels_on):
        base, swept = S.polynomial_separation(coeffs, 0.6)
        assert swept[2] == pytest.approx(0.8) and (0, 1) not in {tuple(p) for p in swept[1].tolist()}
        layered = coeffs.copy()
        layered[0, 2] += 2.8 * BUMP
        again, _ = S.polynomial_separation(layered, 0.6, base=swept)
        full, _ = S.polynomial_separation(layered, 0.6)
    assert not len(base.conflicts)
    assert conflicts(again) == conflicts(full) == {(0, 1)}
    assert again.distance == pytest.approx(full.distance, abs=1e-9) and again.distance == pytest.approx(0.2, abs=1e-6)


@pytest.mark.parametrize("kernels_on", [True, False], ids=["kernel", "numpy"])
@pytest.mark.parametrize("lane", [5.3, 0.5])
def test_the_sweep_finds_every_pair_of_a_quad_far_faster_than_the_rest(kernels_on, lane):
    """A lattice of 64 quads (two heights) drifting slowly and one quad crossing it 40 m in the
    move, along y = ``lane`` (0.5: past the lattice's corner quad, the first in the sweep's
    order): the sweep's cells are sized for the typical (slow) quad, so the fast one must scan
    wider; every pair that comes within thr at any of 4001 sampled times is a candidate."""
    lattice = np.array([[x, y, 0.4 * ((x + y) % 2)] for x in range(8) for y in range(8)], dtype=float) * 1.5
    start = np.vstack([lattice, [[-20.0, lane, 0.0]]])
    goal = np.vstack([lattice + [0.3, 0.2, 0.0], [20.0, lane - 0.1, 0.0]])
    coeffs = straight_coefficients(start, goal)
    thr = 1.0
    with compiled.use_kernels(kernels_on):
        found = {tuple(p) for p in S.candidate_pairs(coeffs, thr).tolist()}
    u = np.linspace(0.0, 1.0, 4001)
    closest = np.full((65, 65), np.inf)
    for p in np.einsum("nkm,sm->snk", coeffs, u[:, None] ** np.arange(11)):
        np.minimum(closest, squareform(pdist(p)), out=closest)
    close = {(i, j) for i, j in zip(*np.nonzero(np.triu(closest <= thr, 1)))}
    assert sum(64 in p for p in close) >= 8 and close <= found


@pytest.mark.parametrize("kernels_on", [True, False], ids=["kernel", "numpy"])
def test_the_branch_and_bound_covers_the_first_and_the_last_window(kernels_on):
    """A pair whose closest approach is at u = 0.03 or u = 0.97 (in the first or the last of the
    eight windows the branch and bound starts from): its minimum is found, achieved and proven;
    checked with another pair, it is a conflict either way."""
    def passing(at, offset):
        start, velocity = np.array([-at * 4.0, offset, 0.0]), np.array([4.0, 0.0, 0.0])
        coeffs = np.zeros((2, 3, 11))
        coeffs[0, :, 0], coeffs[0, :, 1] = start, velocity
        coeffs[1, :, 0] = [0.0, 0.0, 0.0]
        return coeffs[0] - coeffs[1]
    with compiled.use_kernels(kernels_on):
        for at, offset in ((0.03, 0.3), (0.97, 0.4)):
            pair_min, pair_u, lower = S.pair_minimum(passing(at, offset)[None], 0.9, 0.6)
            assert pair_min[0] == pytest.approx(offset, abs=1e-6) and pair_u[0] == pytest.approx(at, abs=1e-3)
            assert offset - 1e-6 <= lower <= pair_min[0]
        pair_min, _, _ = S.pair_minimum(np.stack([passing(0.03, 0.3), passing(0.97, 0.4)]), 0.9, 0.6)
    assert np.all(pair_min < 0.6)


@pytest.mark.parametrize("seed", range(3))
def test_the_layered_straight_check_of_a_move_out_of_the_plane_equals_the_full_check(seed):
    """CAPT's straight paths from a 3-D formation to a planar one, with vertical bumps: the
    pruned layered check (its radius grown by the largest level difference, as the move is not
    planar) equals the full polynomial check."""
    rng = np.random.default_rng(seed)
    start = rng.uniform(-3, 3, (40, 3)) * [1, 1, 0.5]
    target = rng.uniform(-3, 3, (40, 3)) * [1, 1, 0.0]
    goal = target[assign_min_sum(start, target).slot]                # CAPT's assignment: a small tau
    coeffs = np.zeros((40, 3, 11))
    coeffs[..., 0], coeffs[..., :10] = start, coeffs[..., :10] + (goal - start)[..., None] * SMOOTHSTEP
    coeffs[..., 0] = start
    offsets = rng.choice([0.0, 1.5, -1.5], 40)
    coeffs[:, 2] += offsets[:, None] * BUMP
    d0, d1 = start[:, None] - start[None], goal[:, None] - goal[None]
    tau = max(0.0, -np.einsum("ijk,ijk->ij", d0, d1).min())
    pruned = S.layered_straight_separation(coeffs, start, goal, offsets, 0.6, tau)
    full, _ = S.polynomial_separation(coeffs, 0.6)
    assert conflicts(pruned) == conflicts(full)
    assert pruned.distance == pytest.approx(full.distance, abs=1e-9)
