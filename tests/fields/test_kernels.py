"""The compiled V3 (``fields.kernels``) against its numpy original.

Both take the same operations in the same order, and both sum a quad's pair forces in pair
order; they may differ only where numpy's and the compiled code's ``exp`` round differently
(each within an ulp), so the tolerance is a few ulps of the gain: 1e-12 m/s.
"""

import numpy as np
import pytest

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
