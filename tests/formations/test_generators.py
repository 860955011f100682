"""Formation generators: exactly N points at least the spacing apart, text that fills its glyphs."""


import numpy as np
import pytest
from scipy.spatial.distance import pdist

from drake_vrb import formations as F
from drake_vrb.formations import generators as gen
from drake_vrb.math import compiled

# ----------------------------------------------------------------------------------- generators

GENERATOR_CASES = [  # (label, expected N, builder)
    ("line", 7, lambda: F.line(7, 1.1)),
    ("polygon", 6, lambda: F.polygon(6, 1.3)),
    ("polygon perimeter", 13, lambda: F.polygon(13, 0.9, num_sides=4)),
    ("polygon centre", 5, lambda: F.polygon(5, 1.2, num_sides=4, center=True, rotation_deg=45)),
    ("circle", 24, lambda: F.circle(24, spacing=0.8)),
    ("grid", 23, lambda: F.grid(23, 1.0)),
    ("grid columns", 23, lambda: F.grid(23, 1.0, columns=5)),
    ("pyramid", 5, lambda: F.pyramid(5, 1.2)),
    ("pyramid 30", 30, lambda: F.pyramid(30, 1.0)),
    ("pyramid shell", 40, lambda: F.pyramid(40, 1.0, hollow=True)),
    ("sphere", 100, lambda: F.sphere(100, 0.7)),
    ("text relax", 60, lambda: F.from_text("Hi", 60, 0.8)),
    ("text lattice", 300, lambda: F.from_text("MSL", 300, 0.8, method="lattice")),
]


@pytest.mark.parametrize("label,expected_n,build", GENERATOR_CASES, ids=[c[0] for c in GENERATOR_CASES])
def test_generators_give_exactly_n_points_at_spacing(label, expected_n, build):
    formation = build()
    assert formation.num_quads == expected_n
    assert pdist(formation.positions).min() >= formation.safety_diameter * (1 - 1e-9)
    np.testing.assert_allclose(formation.positions.mean(axis=0), 0.0, atol=1e-9)


def test_generator_counts_and_shapes():
    assert np.ptp(F.grid(23, 1.0, columns=5).positions[:, 1]) == 4.0  # 5 columns, 1 m apart
    p = F.pyramid(5, 1.2).positions
    # the paper's Pyramid: a square of side 1.2 and an apex 1.2 from each corner
    apex = np.argmax(p[:, 2])
    np.testing.assert_allclose(np.linalg.norm(p - p[apex], axis=1)[np.arange(5) != apex], 1.2)
    pentagon = F.polygon(5, 1.2).positions
    np.testing.assert_allclose(np.linalg.norm(pentagon - np.roll(pentagon, 1, axis=0), axis=1), 1.2)
    assert np.ptp(np.linalg.norm(pentagon, axis=1)) < 1e-12  # regular: all on one circle


def test_generators_reject_impossible_requests():
    with pytest.raises(ValueError, match="radius"):
        gen.circle_points(12, spacing=1.0, radius=1.0)
    with pytest.raises(ValueError, match="spacing"):
        gen.sphere_points(50, 1.0, radius=1.0)
    with pytest.raises(ValueError, match="do not fit"):
        F.from_text("M", 200, 1.0, height=3.0)
    with pytest.raises(ValueError, match="num_quads"):
        F.line(0, 1.0)


@pytest.mark.parametrize("method", ["auto", "lattice"])
def test_text_is_readable_points_fill_the_glyphs(method):
    formation, outline = F.from_text("M", 200, 1.0, method=method, return_outline=True)
    xy = formation.positions[:, :2]
    assert formation.num_quads == 200
    assert gen.inside_polygons(xy, outline).all(), "every quad lies inside the glyph outline"
    # Evenly spread: every point of the glyph is within 1.5 spacings of some quad, and the
    # letter's own area is what 200 quads at ~1 m spacing need (not a blob or a thin line).
    lo, hi = np.min([p.min(0) for p in outline], 0), np.max([p.max(0) for p in outline], 0)
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 150), np.linspace(lo[1], hi[1], 150))
    grid = np.stack([gx.ravel(), gy.ravel()], axis=1)
    grid = grid[gen.inside_polygons(grid, outline)]
    from scipy.spatial import cKDTree
    gap = cKDTree(xy).query(grid)[0]
    assert gap.max() < 1.5
    # An "M" has its two legs: quads on both outer thirds and in the middle (the V).
    width = hi[0] - lo[0]
    thirds = np.digitize(xy[:, 0], lo[0] + width * np.array([1 / 3, 2 / 3]))
    assert min(np.bincount(thirds, minlength=3)) > 30


def test_text_in_vertical_plane():
    formation = F.from_text("A", 40, 0.8, plane="xz")
    assert np.all(formation.positions[:, 1] == 0) and np.ptp(formation.positions[:, 2]) > 2


def test_farthest_point_sample_kernel_equals_numpy():
    """Equal indices, ties included, on any x86-64 CPU: both paths compute each squared distance
    as (dx dx + dy dy), one IEEE-rounded subtraction, multiplication and addition at a time
    (numba compiles without fast-math, so no fused multiply-add; numpy's einsum runs its baseline
    loop, which has none), so the values are the same bits and the first maximum is the same."""
    rng = np.random.default_rng(8)
    candidates = np.round(rng.uniform(0, 30, size=(900, 2)), 1)  # rounded: ties occur
    picked = {}
    for enabled in (False, True):
        with compiled.use_kernels(enabled):
            picked[enabled] = gen.farthest_point_sample(candidates, 300, 17)
    np.testing.assert_array_equal(picked[True], picked[False])
    assert picked[True][0] == 17 and len(set(picked[True].tolist())) == 300
    # greedy: each pick is the farthest from the ones before
    chosen = candidates[picked[True]]
    gaps = [np.min(np.linalg.norm(chosen[:k] - chosen[k], axis=1)) for k in range(1, 300)]
    assert np.all(np.diff(gaps) <= 1e-12)
