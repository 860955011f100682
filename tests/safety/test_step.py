"""The safety layer's step on synthetic nominals that collide and fly through cylinders: the
guarantee holds at every tick for seeded random scenes, the output is one C4 trajectory, free
space is left alone bit for bit, and quads flow round and re-join."""

import math

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.safety.braking import brake_design
from drake_vrb.safety.certificates import accel_certificate
from drake_vrb.safety.filter import SafetyParams, safety_constants
from drake_vrb.safety.step import MODE_FREE, SafetyConstants, filter_step

PERIODS = (1.0 / 64.0, 1.0 / 128.0)
D, MARGIN = 0.6, 0.325
BOX = (6.87, 8.8, 5.9)


def constants(period, gamma=1.0):
    return SafetyConstants(brake=brake_design(8.0, period, 3.0), period=period, separation=D,
                           metric=np.array([1.0, 1.0, 1.0 / gamma]), margin=MARGIN,
                           accel_horizontal=BOX[0], accel_up=BOX[1], accel_down=BOX[2])


def run(nominal, obstacles, c, x0=None):
    """Filter a nominal sequence (T, N, 5, 3): (outputs, modes (T, N), stats per tick)."""
    outputs = np.empty_like(nominal)
    modes = np.zeros(nominal.shape[:2], dtype=int)
    x = nominal[0].copy() if x0 is None else x0
    outputs[0], memory, stats = x, None, []
    for k in range(1, len(nominal)):
        x, modes[k], tick, memory = filter_step(x, nominal[k - 1], nominal[k], obstacles, c, memory)
        outputs[k] = x
        stats.append(tick)
    return outputs, modes, stats


def sinusoid(t, amplitude, rate, phase):
    """(T, 5) jets of amplitude sin(rate t + phase)."""
    argument = rate * t[:, None] + phase + 0.5 * np.pi * np.arange(5)
    return amplitude * rate ** np.arange(5) * np.sin(argument)


def cruise(points, t, velocity):
    """(T, N, 5, 3) jets of ``points`` (N, 3) moving at ``velocity`` (3,) from a smooth start
    (speed ramps up as 1 - cos over the first 2 s, C-infinity after the ramp is held)."""
    jets = np.zeros((len(t), len(points), 5, 3))
    jets[:, :, 0] = points
    s = np.minimum(t, 2.0)
    ramp = np.stack([0.5 * (s - np.sin(np.pi * s / 2.0) * 2.0 / np.pi),
                     0.5 * (1 - np.cos(np.pi * s / 2.0)),
                     0.5 * (np.pi / 2.0) * np.sin(np.pi * s / 2.0) * (t < 2.0),
                     0.5 * (np.pi / 2.0) ** 2 * np.cos(np.pi * s / 2.0) * (t < 2.0),
                     -0.5 * (np.pi / 2.0) ** 3 * np.sin(np.pi * s / 2.0) * (t < 2.0)], axis=1)
    ramp[:, 0] += np.maximum(t - 2.0, 0.0)  # cruise after the ramp
    jets += ramp[:, None, :, None] * np.asarray(velocity, dtype=float)
    return jets


def grid(nx, ny, spacing, z=2.0):
    xs, ys = (np.arange(nx) - (nx - 1) / 2) * spacing, (np.arange(ny) - (ny - 1) / 2) * spacing
    return np.array([[x, y, z] for x in xs for y in ys])


def clearance(jets, obstacles):
    p = jets[:, :, 0, :2]
    return min((np.hypot(p[..., 0] - x, p[..., 1] - y) - r).min() for x, y, r in obstacles)


def taylor_residual(jets, period):
    """The largest implied crackle between consecutive ticks (m/s^5): the jets are one C4
    trajectory iff this stays O(crackle), a jump of 1 mm in position reads ~1e8 at 1/64 s."""
    a, b = jets[:-1], jets[1:]
    worst = 0.0
    for k in range(5):
        taylor = sum(a[:, :, m] * period ** (m - k) / math.factorial(m - k) for m in range(k, 5))
        worst = max(worst, float(np.abs(b[:, :, k] - taylor).max()) * math.factorial(5 - k) / period ** (5 - k))
    return worst


@pytest.mark.parametrize("period", PERIODS)
def test_free_space_is_left_alone_bit_for_bit(period):
    """Bit for bit on any CPU: a free tick hands on the nominal's values (the array itself, or
    copied), no arithmetic touches them, which is what the filter promises."""
    t = np.arange(int(3.0 / period) + 1) * period
    nominal = cruise(grid(5, 5, 1.2), t, [1.4, 1.4, 0.0])
    outputs, modes, _ = run(nominal, np.array([[60.0, 0.0, 1.0]]), constants(period))
    assert np.array_equal(outputs, nominal) and not modes.any()


def random_scene(seed, period, n=14, k=3, seconds=4.0):
    """n quads from rest on a 1.5 m grid with random sinusoid nominals (~2 m/s, they collide)
    and k random cylinders away from the start."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds / period) + 1) * period
    start = grid(4, 4, 1.5)[:n]
    nominal = np.zeros((len(t), n, 5, 3))
    nominal[:, :, 0] = start
    for i in range(n):
        for axis, amplitude in ((0, 2.0), (1, 2.0), (2, 0.4)):
            for _ in range(2):
                jet = sinusoid(t, amplitude * rng.uniform(0.3, 1.0), rng.uniform(0.3, 1.2), rng.uniform(0, 2 * np.pi))
                jet[:, 0] -= jet[0, 0]
                nominal[:, i, :, axis] += jet
    obstacles = []
    while len(obstacles) < k:
        centre, radius = rng.uniform(-4, 6, 2), rng.uniform(0.3, 1.0)
        if np.all(np.hypot(*(start[:, :2] - centre).T) > radius + 1.0):
            obstacles.append([*centre, radius])
    x0 = np.zeros_like(nominal[0])
    x0[:, 0] = start  # at rest: certified
    return nominal, np.array(obstacles), x0


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("period", PERIODS)
def test_guarantee_holds_for_random_nominals(seed, period):
    gamma = 1.0 + 0.5 * seed
    nominal, obstacles, x0 = random_scene(seed, period)
    outputs, modes, stats = run(nominal, obstacles, constants(period, gamma), x0)
    metric = np.array([1.0, 1.0, 1.0 / gamma])
    assert all(s["entry_violations"] == 0 and s["unresolved"] == 0 and s.get("accel_unresolved", 0) == 0
               for s in stats)
    pair = min(pdist(outputs[k, :, 0] * metric).min() for k in range(len(outputs)))
    assert pair >= D - 1e-9  # (a)
    assert clearance(outputs, obstacles) >= MARGIN - 1e-9  # (b)
    nominal_pair = min(pdist(nominal[k, :, 0] * metric).min() for k in range(len(nominal)))
    assert nominal_pair < D or clearance(nominal, obstacles) < MARGIN  # the filter had work to do
    assert modes.any()
    assert taylor_residual(outputs, period) < 3e4  # (c) one C4 trajectory
    acceleration = outputs[:, :, 2]
    assert np.hypot(acceleration[..., 0], acceleration[..., 1]).max() <= BOX[0] + 1e-9
    assert acceleration[..., 2].max() <= BOX[1] + 1e-9 and acceleration[..., 2].min() >= -BOX[2] - 1e-9


@pytest.mark.parametrize("period", PERIODS)
def test_a_nominal_through_a_cylinder_goes_round_and_rejoins(period):
    t = np.arange(int(14.0 / period) + 1) * period
    nominal = cruise(np.array([[-8.0, 0.0, 2.0]]), t, [2.0, 0.0, 0.0])
    obstacles = np.array([[0.0, 0.0, 0.5]])  # straight on the path, through its axis
    outputs, modes, _ = run(nominal, obstacles, constants(period))
    assert clearance(nominal, obstacles) < -0.4
    assert clearance(outputs, obstacles) >= MARGIN - 1e-9
    assert modes.any() and modes[-1, 0] == MODE_FREE
    assert np.linalg.norm(outputs[-1, 0, 0] - nominal[-1, 0, 0]) < 0.1  # caught up again


def test_two_quads_head_on_pass_each_other():
    period = 1.0 / 64.0
    t = np.arange(int(10.0 / period) + 1) * period
    nominal = np.concatenate([cruise(np.array([[-5.0, 0.0, 2.0]]), t, [1.5, 0, 0]),
                              cruise(np.array([[5.0, 0.0, 2.0]]), t, [-1.5, 0, 0])], axis=1)
    outputs, _, _ = run(nominal, np.zeros((0, 3)), constants(period))
    gap = np.linalg.norm(outputs[:, 0, 0] - outputs[:, 1, 0], axis=-1)
    assert gap.min() >= D - 1e-9
    assert outputs[-1, 0, 0, 0] > 3.0 and outputs[-1, 1, 0, 0] < -3.0  # they passed


def test_constants_made_directly_default_to_the_documented_settings():
    """SafetyConstants made without a scenario re-join and slow the VRB as docs/scenarios.md's
    defaults say (rejoin_error 0.5 m, rejoin_speed 1 m/s, slow_onset 1 m, slow_distance 2 m), and
    certify movers over 10 / brake_rate = 1.25 s at the default brake_rate 8 -- what a scenario's
    SafetyParams make."""
    direct = constants(PERIODS[0])
    configured = safety_constants(SafetyParams(), QuadrotorParams(), D, PERIODS[0])
    documented = {"rejoin_error": 0.5, "rejoin_speed": 1.0, "slow_onset": 1.0, "slow_distance": 2.0,
                  "mover_horizon": 10.0 / 8.0}
    for name, value in documented.items():
        assert getattr(direct, name) == getattr(configured, name) == value, name


def test_an_acceleration_inside_the_box_is_not_braked():
    """At the first tick (every quad checked): a quad accelerating at 0.95 of the horizontal box
    from rest (its braked acceleration stays 0.28 m/s^2 inside the box: certified, but by
    little) keeps its nominal bit for bit, and no acceleration brake is counted."""
    c = constants(PERIODS[0])
    x = np.zeros((2, 5, 3))
    x[:, 0] = [[0.0, 0.0, 2.0], [10.0, 0.0, 2.0]]
    x[1, 2, 0] = 0.95 * BOX[0]
    assert 0.0 < accel_certificate(x, c)[1] < 0.5
    out, mode, stats, _ = filter_step(x, x, x, np.zeros((0, 3)), c, None)
    assert np.array_equal(out, x) and not mode.any() and stats["accel_brakes"] == 0
