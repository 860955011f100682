"""Modes of the whole loop at hover: where the stages put their poles, grouped by mode shape."""

import numpy as np
import pytest

from drake_vrb.analysis.assembly import linearize_swarm
from drake_vrb.analysis.modes import eigenvalues, grouped, stability
from drake_vrb.analysis.operating_point import stick_for, trimmed_diagram
from drake_vrb.scenario import load_scenario


@pytest.fixture(scope="module")
def exp1(repo):
    scenario = load_scenario(repo / "diagrams/paper_exp1_five_quads.yaml")
    diagram, context, _ = trimmed_diagram(scenario)
    return scenario, linearize_swarm(diagram, context, scenario.config.rates.planning)


def test_the_chains_poles_are_where_they_are_designed(exp1):
    """Stick filter -1/tau, VRB -a and -alpha, formation -A and the smoothing rate lambda, and the
    flight core's z channel s^2 + kv s + kp (decoupled at hover), as continuous equivalents; the
    repeated chain poles (defective) to their eigenvalues' scatter, (1e-16)^(1/4) of z."""
    scenario, linear = exp1
    modes = grouped(eigenvalues(linear))
    config = scenario.config
    expected = {"stick filter": [-1.0 / config.joystick.time_constant],
                "VRB": [-config.vrb_dynamics.a, -config.vrb_dynamics.alpha],
                "formation": [-config.fields.formation_gain, -config.fields.smoothing_rate],
                "translation": list(np.roots([1.0, config.controller.kv[2], config.controller.kp[2]]))}
    for family, poles in expected.items():
        found = [m.lam for m in modes if m.family == family]
        # the chains are discretised exactly; the flight core is sampled, which moves its faster
        # z pole by about lambda^2 h / 2 (4 % at 1/128 s)
        tolerance = 0.05 if family == "translation" else 1e-3
        for pole in poles:
            assert min(abs(lam - pole) for lam in found) < tolerance * abs(pole), (family, pole, found)
    verdict = stability(eigenvalues(linear))
    assert verdict["stable"] and verdict["integrators"] == 4  # the VRB's x, y, z and yaw
    assert verdict["slowest"].family == "formation"  # V0's relaxation at A = 1/s
    n = scenario.num_quads
    assert sum(m.count for m in modes if m.family == "formation") == 15 * n
    assert sum(m.count for m in modes if m.family in ("translation", "attitude")) == 12 * n


def test_stick_for_a_cruise(repo):
    scenario = load_scenario(repo / "diagrams/paper_exp1_five_quads.yaml")
    dynamics = scenario.config.vrb_dynamics
    command = stick_for(scenario, (0.5, 0.0, 0.2))
    assert command == pytest.approx([0.0, 0.5 * dynamics.a / dynamics.e1, 0.0, 0.2 * dynamics.a / dynamics.e2])
    with pytest.raises(ValueError, match="beyond full stick"):
        stick_for(scenario, (5.0, 0.0, 0.0))
