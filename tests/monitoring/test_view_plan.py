"""Tests of drake_vrb.monitoring.view_plan: the representation and rates chosen by size."""

import dataclasses

import pytest

from drake_vrb.monitoring.view_plan import (
    CLOUD,
    FULL,
    REPLAY_KEY_BYTES,
    VisualizationConfig,
    choose_view,
)


@pytest.mark.parametrize("num_quads, expected", [(1, FULL), (5, FULL), (10, FULL), (11, CLOUD),
                                                 (200, CLOUD), (1000, CLOUD), (5000, CLOUD)])
def test_representation_by_size(num_quads, expected):
    plan = choose_view(VisualizationConfig(), num_quads, num_edges=2 * num_quads)
    assert plan.representation == expected
    # The full view poses every quad, the cloud view the VRB frame and a few highlighted quads.
    assert plan.num_highlighted == (0 if expected == FULL else min(2, num_quads))
    assert ("full geometry, posed" in plan.describe()) == (expected == FULL)


def test_overrides_force_a_representation_and_its_rates_follow_the_budgets():
    config = VisualizationConfig(representation="full")
    plan = choose_view(config, 5000, num_edges=10000)
    assert plan.full
    # 5000 SetTransform messages per frame within 300 messages/s: a frame every 17 s live.
    posed_per_second = plan.rate(plan.live_pose_every) * 5001
    assert posed_per_second <= config.live_messages_per_s - 40
    # The replay keys every quad at a low rate (interpolated) within half its budget.
    assert plan.rate(plan.replay_pose_every) * 5001 * REPLAY_KEY_BYTES <= 0.5 * config.replay_mb_per_s * 1e6
    assert plan.rate(plan.replay_pose_every) < 2.0
    cloud = choose_view(VisualizationConfig(representation="cloud", highlight=[2, 3, 4]), 5, num_edges=8)
    assert cloud.representation == CLOUD and cloud.highlight == (2, 3, 4) and cloud.num_highlighted == 3
    assert "quads [2, 3, 4] in full geometry" in cloud.describe()
    small = choose_view(VisualizationConfig(full_geometry_max=100), 50)
    assert small.full
    assert choose_view(VisualizationConfig(highlight_count=0), 200).num_highlighted == 0


def test_rates_and_shares():
    config = VisualizationConfig()
    plan = choose_view(config, 200, num_edges=460)
    assert plan.rate(plan.live_pose_every) == 32.0 and plan.rate(plan.shape_every) == 8.0
    assert plan.rate(plan.feedback_every) == 8.0
    assert plan.live_cloud_bytes_per_s + plan.live_edge_bytes_per_s == pytest.approx(1e6)
    assert plan.live_cloud_bytes_per_s == pytest.approx(2 * plan.live_edge_bytes_per_s)
    assert (plan.replay_cloud_bytes_per_s + plan.replay_edge_bytes_per_s + plan.replay_pose_bytes_per_s
            == pytest.approx(2e6))
    no_edges = choose_view(config, 200)
    assert no_edges.live_edge_bytes_per_s == 0 and no_edges.live_cloud_bytes_per_s == pytest.approx(1e6)
    assert plan.shape_tolerance == pytest.approx(0.0375)  # a quarter of the 0.15 m arm
    assert choose_view(config, 5).shape_tolerance == 0.01
    assert choose_view(dataclasses.replace(config, shape_tolerance=0.2), 200).shape_tolerance == 0.2
    slow = choose_view(dataclasses.replace(config, period=0.25), 10)
    assert slow.live_pose_every == 1 and slow.feedback_every == 1


@pytest.mark.parametrize("changes, message", [
    ({"representation": "mesh"}, "representation: expected one of"),
    ({"full_geometry_max": -1}, "full_geometry_max"),
    ({"highlight_count": 1.5}, "highlight_count"),
    ({"low_margin": -0.1}, "low_margin"),
    ({"live_mb_per_s": 0.0}, "live_mb_per_s"),
    ({"replay_mb_per_s": float("inf")}, "replay_mb_per_s"),
    ({"live_messages_per_s": 20.0}, "live_messages_per_s"),
])
def test_bad_configuration_names_the_key(changes, message):
    with pytest.raises(ValueError, match=message):
        VisualizationConfig(**changes)


def test_highlight_indices_are_checked_against_the_swarm():
    with pytest.raises(ValueError, match=r"highlight: quad indices must be in \[0, 9\], got \[10\]"):
        choose_view(VisualizationConfig(highlight=[2, 10]), 10)
