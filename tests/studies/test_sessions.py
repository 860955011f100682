"""Random sessions: deterministic in the seed, sticks in range, cylinders on the flown path and
never on the initial formation."""

import numpy as np
import pytest

from drake_vrb.scenario import load_scenario, resolve_scenario
from drake_vrb.studies.sessions import SessionParams, dry_run_vrb_path, random_session

BASE = """
num_quads: 5
formations: {formations}
initial_vrb: {{position: [0.0, 0.0, 1.5], yaw: 0.3}}
"""


@pytest.fixture(scope="module")
def base(tmp_path_factory, repo):
    path = tmp_path_factory.mktemp("base") / "base.yaml"
    path.write_text(BASE.format(formations=repo / "formations" / "five_quads.yaml"))
    return load_scenario(path)


@pytest.mark.parametrize("full_stick", [False, True])
def test_sessions_are_valid_and_cylinders_sit_on_the_flown_path(base, full_stick):
    params = SessionParams(duration=20.0, full_stick=full_stick)
    for seed in range(4):
        config = random_session(base, seed, params)
        assert config == random_session(base, seed, params)  # deterministic
        loaded = resolve_scenario(config, f"seed {seed}")  # valid: the start clears every cylinder
        sticks = np.array(config.operator.joystick)[:, 1:]
        assert np.all(np.abs(sticks) <= 1.0) and np.all(np.abs(sticks[:, 3]) <= params.throttle)
        if full_stick:
            assert np.all(sticks[1:, 1] == 1.0)
        assert params.num_cylinders[0] <= len(config.obstacles) <= params.num_cylinders[1]
        t, path = dry_run_vrb_path(config, config.operator, base.library.names)
        reach = max(np.hypot(*f.positions[:, :2].T).max() for f in base.library)
        for x, y, radius in loaded.obstacles:
            assert params.radius[0] <= radius <= params.radius[1]
            assert np.hypot(path[:, 0] - x, path[:, 1] - y).min() <= reach + 1e-9


def test_different_seeds_differ(base):
    a, b = random_session(base, 1), random_session(base, 2)
    assert a.operator.joystick != b.operator.joystick and a.obstacles != b.obstacles
