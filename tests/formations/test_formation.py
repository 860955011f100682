"""Formations (Def. 3): the shipped libraries match the paper, the constructor validates."""

import os

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from drake_vrb import formations as F

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
FIVE = os.path.join(REPO, "formations", "five_quads.yaml")
MSL = os.path.join(REPO, "formations", "msl_200.yaml")


# ----------------------------------------------------------------------------------- shipped files

def test_five_quad_library_matches_the_paper(five):
    assert five.names == ["Trapezoid", "Line", "Pentagon", "Pyramid", "Square"]
    assert five.num_quads == 5
    assert not five["Pyramid"].is_planar
    assert all(five[n].is_planar for n in five.names if n != "Pyramid")
    assert len(five.transformations()) == 20


@pytest.mark.parametrize("path", [FIVE, MSL])
def test_every_shipped_formation_validates(path, request):
    library = request.getfixturevalue("five" if path == FIVE else "msl")
    for formation in library:
        # Re-validate from the raw numbers through the public constructor.
        again = F.Formation(formation.name, np.array(formation.positions), formation.safety_diameter)
        assert again.num_quads == library.num_quads
        np.testing.assert_allclose(formation.positions.mean(axis=0), 0.0, atol=1e-9)
        assert pdist(formation.positions).min() >= formation.safety_diameter
        assert len(formation.edges) >= formation.num_quads - 1


def test_letters_span_a_few_tens_of_metres(msl):
    assert msl.names == ["M", "S", "L"] and msl.num_quads == 200
    for formation in msl:
        extent = np.ptp(formation.positions, axis=0)
        assert 10.0 < extent[:2].max() < 60.0 and extent[2] == 0.0


# ----------------------------------------------------------------------------------- formation errors

def test_formation_constructor_validates():
    good = np.array([[0, 0, 0], [1, 0, 0], [-1, 0, 0.0]])
    with pytest.raises(F.FormationError, match="points 0 and 1 are 0.5 m apart"):
        F.Formation("tight", good * 0.5, 0.6)
    with pytest.raises(F.FormationError, match="non-finite"):
        F.Formation("nan", np.where(good == 1, np.nan, good), 0.6)
    with pytest.raises(F.FormationError, match=r"shape \(N, 3\)"):
        F.Formation("flat", good[:, :2], 0.6)
    with pytest.raises(F.FormationError, match="centroid"):
        F.Formation("off", good + 1.0, 0.6)
    moved = F.Formation("off", good + 1.0, 0.6, recenter=True)
    np.testing.assert_allclose(moved.positions, good)
    np.testing.assert_allclose(moved.recentred_by, 1.0)
    with pytest.raises(F.FormationError, match="edges"):
        F.Formation("edges", good, 0.6, edges=[[0, 3]])
    assert F.Formation("edges", good, 0.6, edges=[[0, 1], [0, 2]]).edges.shape == (2, 2)
