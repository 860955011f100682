"""The compiled fields (``fields.kernels``: V3, and V2 of the cylinders) against their numpy
originals.

Both take the same operations in the same order, and both sum a quad's pair forces in pair
order; they may differ only where numpy's and the compiled code's ``exp`` round differently
(each within an ulp), so the tolerance is a few ulps of the gain: 1e-12 m/s.
"""

import numpy as np
import pytest

from drake_vrb.fields.field_system import VectorFieldSystem
from drake_vrb.fields.fields import VectorFieldParams, swarm_profile, v3_pair_field
from drake_vrb.fields.kernels import pair_index
from drake_vrb.math import compiled


@pytest.mark.parametrize("planar", [False, True])
def test_compiled_v3_matches_numpy(planar):
    rng = np.random.default_rng(7)
    n = 400
    r = rng.uniform(0, 8, (n, 3)) * [1, 1, 0.2]
    r[1] = r[0]                                              # coincident: pushed along x
    smoothed = r + rng.normal(size=r.shape) * 0.1
    i, j = np.triu_indices(n, 1)
    near = np.flatnonzero(np.sum((r[i] - r[j]) ** 2, 1) < 1.6 ** 2)   # candidates beyond the cut-off too
    pairs = np.stack([i[near], j[near]], 1)
    rng.shuffle(pairs)                                       # any order of pairs
    params = VectorFieldParams(swarm_planar=planar)
    profile = swarm_profile(params)
    for lagged in (None, smoothed):
        with compiled.use_kernels(False):
            reference = v3_pair_field(r, pairs, params, profile, lagged)
        with compiled.use_kernels(True):
            fast = v3_pair_field(r, pairs, params, profile, lagged)
            indexed = v3_pair_field(r, pairs, params, profile, lagged, pair_index(pairs, n))
        assert np.count_nonzero(reference.any(axis=1)) > 100
        np.testing.assert_allclose(fast, reference, rtol=0, atol=1e-12)
        assert np.array_equal(fast, indexed)
        assert fast[0, 0] != 0.0


def test_compiled_v3_is_none_without_a_pair_inside_the_cut_off():
    params = VectorFieldParams()
    r = np.array([[0.0, 0, 0], [5.0, 0, 0]])
    with compiled.use_kernels(True):
        assert v3_pair_field(r, np.array([[0, 1]]), params, swarm_profile(params)) is None


@pytest.mark.parametrize("count", [1, 2, 5])
def test_compiled_cylinder_field_matches_numpy(count):
    """V2 of ``count`` cylinders on quads scattered round them, some at rest, the VRB turning:
    the same rows, and the same field to round-off."""
    rng = np.random.default_rng(8 + count)
    obstacles = np.c_[rng.uniform(-8, 8, (count, 2)), rng.uniform(0.3, 2.0, count)]
    system = VectorFieldSystem(1500, obstacles, VectorFieldParams())
    r = rng.uniform(-12, 12, (1500, 3))
    smoothed = r + rng.normal(size=r.shape) * 0.2
    velocities = rng.normal(size=r.shape)
    velocities[:40] *= 1e-3                                  # at rest: the default sense
    vrb = np.zeros((2, 5, 3))
    vrb[0, :2] = rng.normal(size=(2, 3))
    vrb[1, 0, 2], vrb[1, 1, 2] = 0.7, 0.3
    with compiled.use_kernels(False):
        rows, reference = system._obstacle_field(r, smoothed, vrb, velocities)
    with compiled.use_kernels(True):
        fast_rows, fast = system._obstacle_field(r, smoothed, vrb, velocities)
    assert 100 < len(rows) < 1500
    assert np.array_equal(fast_rows, rows)
    np.testing.assert_allclose(fast, reference, rtol=0, atol=1e-12)
