"""Moving obstacles (drake_vrb.geometry.movers) as a sweep ships them to its workers: a scenario
with scripted movers pickles, and the unpickled movers follow the same trajectory."""

import dataclasses
import pickle

import numpy as np

from drake_vrb.scenario import load_scenario
from drake_vrb.studies.plan import expand
from drake_vrb.studies.sweep_file import load_sweep


def test_a_scenario_with_a_scripted_mover_pickles_and_moves_the_same(repo):
    scenario = load_scenario(repo / "diagrams" / "person_crossing.yaml")
    (mover,) = scenario.world.movers
    (copy,) = pickle.loads(pickle.dumps(scenario)).world.movers
    position = mover.trajectory[0]
    # The same keyframes give the same cubic: the samples agree to round-off of its evaluation.
    for t in np.linspace(position.start_time() - 1.0, position.end_time() + 1.0, 41):
        np.testing.assert_allclose(copy.scripted_motion(t), mover.scripted_motion(t), rtol=0, atol=1e-12)
    assert copy.motion == mover.motion and copy.feed is None


def test_the_batteries_runs_with_movers_pickle(repo):
    """The first run of each battery family with crossing movers (five quads) survives pickling
    with its movers and their keyframes."""
    checked = 0
    for name in ("safety_battery", "real_world_battery"):
        sweep = load_sweep(repo / "diagrams" / "sweeps" / f"{name}.yaml")
        families = tuple(dataclasses.replace(family, sessions=dataclasses.replace(family.sessions, count=1))
                         for family in sweep.families
                         if family.sessions.num_movers[1] > 0 and family.base.num_quads == 5)
        for run in expand(dataclasses.replace(sweep, families=families)):
            movers = pickle.loads(pickle.dumps(run.scenario)).world.movers
            assert [m.motion.keyframes for m in movers] == [m.motion.keyframes for m in run.scenario.world.movers]
            checked += bool(movers)
    assert checked >= 2
