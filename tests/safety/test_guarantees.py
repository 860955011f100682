"""The safety layer against what README.md promises in metres ("Safety: what is guaranteed") and
against its documented settings (docs/scenarios.md), not against its own constants.

Every expected number is computed here from the README and the quad's parameters: the margin
off a cylinder is ``obstacle_margin`` (0.1 m) plus the body radius (half the 0.45 m contact
distance of the default quad), pairs keep the library's safety diameter D (0.6 m) in the metric
diag(1, 1, 1/gamma), the acceleration box is ``g tan(max_tilt)`` horizontally, ``thrust_use`` of
the thrust above hover up and ``descent`` g down. The layer is configured the way a scenario
configures it (``SafetyParams`` -> ``safety_constants``) and its outputs are measured: the
references it hands on, a dense simulation of the brake behind its certificates, the status
it reports. Each documented setting is shown to change what the layer does.
"""

import dataclasses
import math
import re

import numpy as np
import pytest
import scipy.linalg
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource
from scipy.spatial.distance import pdist

from drake_vrb.geometry.shapes import set_motion
from drake_vrb.math import compiled
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.safety.certificates import as_shape_table, certificate_value, obstacle_certificate, pair_certificate
from drake_vrb.safety.filter import STATUS, SafetyFilter, SafetyParams, safety_constants
from drake_vrb.safety.step import MODE_BRAKE, MODE_FREE, MODE_SLIDE, filter_step

PERIOD = 1.0 / 64.0
QUAD = QuadrotorParams()                 # the default quad: contact at 0.45 m centre to centre
BODY_RADIUS = 0.45 / 2
README_MARGIN = 0.1 + BODY_RADIUS        # obstacle_margin + body radius
README_D = 0.6                           # the shipped libraries' safety diameter
ROUND_OFF = 1e-9                         # m: the layer's accounting tolerance (SafetyConstants)


def configured(separation=README_D, **settings):
    """The layer's constants as a scenario makes them, for SafetyParams(**settings)."""
    return safety_constants(SafetyParams(**settings), QUAD, separation, PERIOD)


def readme_box(max_tilt=35.0, thrust_use=0.6, descent=0.6):
    """(horizontal, up, down) m/s^2 of the README's acceleration box for the default quad."""
    g = QUAD.gravity
    thrust_to_weight = 4 * QUAD.force_constant * QUAD.max_rotor_thrust / (QUAD.mass * g)
    return g * math.tan(math.radians(max_tilt)), thrust_use * (thrust_to_weight - 1.0) * g, descent * g


def straight(start, velocity, seconds):
    """(T, N, 5, 3) jets of quads flying at constant ``velocity`` (N, 3) from ``start`` (N, 3)."""
    t = np.arange(int(round(seconds / PERIOD)) + 1) * PERIOD
    jets = np.zeros((len(t), len(start), 5, 3))
    jets[:, :, 0] = start + t[:, None, None] * velocity
    jets[:, :, 1] = velocity
    return jets


def waves(start, seconds, seed, amplitude=1.5, rates=(0.5, 2.0)):
    """(T, N, 5, 3) jets of quads on ``start`` (N, 3) flying sums of random sinusoids (exact
    derivatives) of up to ``amplitude`` (m, a third of it in z) at angular ``rates`` (rad/s)."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(seconds / PERIOD)) + 1) * PERIOD
    jets = np.zeros((len(t), len(start), 5, 3))
    order = np.arange(5)
    for i in range(len(start)):
        for axis, scale in ((0, 1.0), (1, 1.0), (2, 0.3)):
            for _ in range(2):
                size, rate, phase = amplitude * scale * rng.uniform(0.4, 1.0), rng.uniform(*rates), rng.uniform(0, 7)
                jets[:, i, :, axis] += size * rate ** order * np.sin(rate * t[:, None] + phase + order * np.pi / 2)
    jets[:, :, 0] += start - jets[0, :, 0]
    return jets


def at_rest(jets):
    """The jets' positions at rest (a valid start: the formation at rest)."""
    rest = np.zeros_like(jets)
    rest[:, 0] = jets[:, 0]
    return rest


def fly(nominal, obstacles, c, start=None):
    """Filter a nominal sequence from ``start`` (default: the nominal's first jets):
    (references (T, N, 5, 3), modes (T, N), stats per tick)."""
    outputs = np.empty_like(nominal)
    modes = np.zeros(nominal.shape[:2], dtype=int)
    outputs[0], memory, stats = nominal[0] if start is None else start, None, []
    for k in range(1, len(nominal)):
        outputs[k], modes[k], tick, memory = filter_step(outputs[k - 1], nominal[k - 1], nominal[k], obstacles, c,
                                                         memory)
        stats.append(tick)
    return outputs, modes, stats


def clearance(jets, obstacles):
    """(T,) least distance from a reference to a cylinder surface (m)."""
    p = jets[:, :, None, 0, :2] - obstacles[None, None, :, :2]
    return (np.linalg.norm(p, axis=-1) - obstacles[:, 2]).min(axis=(1, 2))


def separation(jets, gamma):
    """(T,) least pair distance in the README's metric diag(1, 1, 1/gamma) (m)."""
    return np.array([pdist(p * [1.0, 1.0, 1.0 / gamma]).min() for p in jets[:, :, 0]])


# ------------------------------------------------------------------------- the settings

def test_the_documented_defaults_are_the_defaults(repo):
    """docs/scenarios.md's table of ``safety.*`` keys gives every setting's default; the
    README's numbers (obstacle_margin 0.1 m, brake_rate 8, ...) are those defaults."""
    documented = {}
    for key, text in re.findall(r"^\| `safety\.(\w+)` \| ([^|]+) \|", (repo / "docs" / "scenarios.md").read_text(),
                                re.MULTILINE):
        documented.setdefault(key, text.strip())     # (the first table: defaults; the second: ranges)
    defaults = SafetyParams()
    assert sorted(documented) == sorted(field.name for field in dataclasses.fields(SafetyParams))
    for key, text in documented.items():    # (a number may be followed by what it stands for)
        assert getattr(defaults, key) == (True if text == "true" else float(text.split()[0])), key
    assert (defaults.obstacle_margin, defaults.brake_rate) == (0.1, 8.0)


@pytest.mark.parametrize("key, refused, accepted", [
    ("obstacle_margin", 0.0, 1e-3), ("brake_rate", 0.0, 0.5), ("rejoin_rate", -1.0, 0.5), ("rejoin_error", 0.0, 0.1),
    ("rejoin_speed", 0.0, 0.1), ("slow_distance", 0.0, 0.1), ("slow_onset", -0.1, 0.0), ("downwash_ratio", 0.99, 1.0),
    ("max_tilt", 80.0, 79.9), ("thrust_use", 1.0, 0.99), ("descent", 1.0, 0.99)])
def test_a_setting_out_of_its_documented_range_is_refused_by_name(key, refused, accepted):
    """docs/scenarios.md's ranges at their ends: a value just outside is refused with the
    setting's name, one at or just inside is taken."""
    with pytest.raises(ValueError, match=f"SafetyParams.*{key}"):
        SafetyParams(**{key: refused})
    assert getattr(SafetyParams(**{key: accepted}), key) == accepted


def test_a_box_the_quad_cannot_fly_is_refused():
    """The box's corner (full horizontal and full upward acceleration) needs a thrust of
    m hypot(g tan(max_tilt), g + up); the default quad has 2.5 times its weight: 60 degrees
    with thrust_use 0.9 needs more (refused, naming both settings), 35 degrees with 0.6 less."""
    g = QUAD.gravity
    thrust_to_weight = 4 * QUAD.force_constant * QUAD.max_rotor_thrust / (QUAD.mass * g)
    for max_tilt, thrust_use in ((60.0, 0.9), (35.0, 0.6), (45.0, 0.75)):
        needed = math.hypot(math.tan(math.radians(max_tilt)), 1.0 + thrust_use * (thrust_to_weight - 1.0))
        settings = SafetyParams(max_tilt=max_tilt, thrust_use=thrust_use)
        if needed > thrust_to_weight:
            with pytest.raises(ValueError, match="max_tilt.*thrust_use"):
                settings.acceleration_box(QUAD)
        else:
            assert settings.acceleration_box(QUAD) == pytest.approx(readme_box(max_tilt, thrust_use))


# ------------------------------------------------------------------------- (b) cylinders

@pytest.mark.parametrize("obstacle_margin", [0.1, 0.4])
def test_a_reference_flown_at_a_cylinder_keeps_the_readme_margin_and_no_more(obstacle_margin):
    """A quad flown at 1 m/s through a cylinder's axis slides round it: its reference stays at
    least obstacle_margin + body radius off the surface, and passes within 3 cm of that (the
    setting sets the clearance; the layer does not hold the quad off further)."""
    obstacles = np.array([[0.0, 0.0, 0.5]])
    nominal = straight(np.array([[-6.0, 0.0, 2.0]]), np.array([[1.0, 0.0, 0.0]]), 10.0)
    references, modes, stats = fly(nominal, obstacles, configured(obstacle_margin=obstacle_margin))
    margin = obstacle_margin + BODY_RADIUS
    assert clearance(nominal, obstacles).min() < -0.4                     # the nominal goes through
    assert clearance(references, obstacles).min() >= margin - ROUND_OFF
    assert clearance(references, obstacles).min() <= margin + 0.03
    assert references[-1, 0, 0, 0] > 3.0 and modes.any()                  # it went past, by the layer
    assert all(s["entry_violations"] == s["unresolved"] == s["accel_brakes"] == 0 for s in stats)


def test_a_quad_flows_round_a_cylinder_counter_clockwise_and_rejoins():
    """Straight at a cylinder's axis (an exact tie) at 1 m/s: the reference turns counter-
    clockwise (to the right of the flight, -y), flows round at the margin without stopping
    (past the cylinder 1 s after its nominal, never more than 1.6 m behind it), and re-joins."""
    obstacles = np.array([[0.0, 0.0, 0.5]])
    nominal = straight(np.array([[-6.0, 0.0, 2.0]]), np.array([[1.0, 0.0, 0.0]]), 12.0)
    references, modes, _ = fly(nominal, obstacles, configured())
    y = references[:, 0, 0, 1]
    assert y.min() < -(0.5 + README_MARGIN) and y.max() < 0.15
    deviation = np.linalg.norm(references[:, 0, 0] - nominal[:, 0, 0], axis=-1)
    assert deviation.max() < 1.6 and deviation[-1] < 0.1 and modes[-1, 0] == MODE_FREE
    past = np.flatnonzero(references[:, 0, 0, 0] > 0.5 + README_MARGIN)[0] * PERIOD
    assert past < (6.0 + 0.5 + README_MARGIN) / 1.0 + 1.0


def test_quads_meeting_head_on_both_keep_right():
    """Two quads flown at each other along one line (an exact tie) pass, each keeping to its
    right, and keep D apart."""
    nominal = np.concatenate([straight(np.array([[-5.0, 0.0, 2.0]]), np.array([[1.5, 0.0, 0.0]]), 7.0),
                              straight(np.array([[5.0, 0.0, 2.0]]), np.array([[-1.5, 0.0, 0.0]]), 7.0)], axis=1)
    references, _, _ = fly(nominal, np.zeros((0, 3)), configured())
    left_to_right, right_to_left = references[:, 0, 0, 1], references[:, 1, 0, 1]
    assert left_to_right.min() < -0.2 and left_to_right.max() < 0.1            # its right: -y
    assert right_to_left.max() > 0.2 and right_to_left.min() > -0.1            # its right: +y
    assert separation(references, 1.0).min() >= README_D - ROUND_OFF
    assert references[-1, 0, 0, 0] > 3.0 and references[-1, 1, 0, 0] < -3.0


@pytest.mark.parametrize("heading", [45.0, 135.0, 225.0, 315.0])
def test_the_quad_approaching_from_behind_brakes_not_the_one_ahead(heading):
    """A quad catching up with another from behind (1.5 m/s against 0.5 m/s along a diagonal
    of any quadrant, the one ahead also drifting sideways; their nominals meet at 3 s), listed
    first or second: the layer brakes the one approaching faster, so the one ahead keeps its
    nominal, bit for bit."""
    angle = np.radians(heading)
    line, side = np.array([np.cos(angle), np.sin(angle), 0.0]), np.array([np.sin(angle), -np.cos(angle), 0.0])
    v_ahead, v_behind = 0.5 * line + 0.15 * np.sqrt(2.0) * side, 1.5 * line
    ahead = straight(np.array([[0.0, 0.0, 2.0]]), v_ahead[None], 6.0)
    behind = straight(np.array([[0.0, 0.0, 2.0]]) + 3.0 * (v_ahead - v_behind), v_behind[None], 6.0)
    for first_ahead in (True, False):
        nominal = np.concatenate([ahead, behind] if first_ahead else [behind, ahead], axis=1)
        k, other = (0, 1) if first_ahead else (1, 0)
        references, modes, _ = fly(nominal, np.zeros((0, 3)), configured())
        assert separation(nominal, 1.0).min() < 0.3 and separation(references, 1.0).min() >= README_D - ROUND_OFF
        assert not modes[:, k].any() and np.array_equal(references[:, k], nominal[:, k])
        assert modes[:, other].any()


def test_a_start_that_breaks_the_guarantee_is_counted_not_hidden():
    """A start closer than the margin to a cylinder (0.2 m) and a pair closer than D (0.5 m):
    every tick counts both as entry violations and as unresolved, reports the certificates'
    exact (negative) values in metres, and brakes those quads; the others fly free."""
    obstacles = np.array([[0.0, 0.0, 0.5]])
    start = np.array([[0.7, 0.0, 2.0], [4.0, 0.0, 2.0], [4.5, 0.0, 2.0], [8.0, 0.0, 2.0]])
    _, modes, stats = fly(straight(start, np.zeros((4, 3)), 0.25), obstacles, configured())
    for tick in stats:
        assert tick["entry_violations"] == tick["unresolved"] == 2
        assert tick["min_obstacle_certificate"] == pytest.approx(0.2 - README_MARGIN, abs=1e-12)
        assert tick["min_pair_certificate"] == pytest.approx(0.5 - README_D, abs=1e-12)
    assert (modes[1:, :3] != MODE_FREE).all() and not modes[:, 3].any()


# ------------------------------------------------------------------------- (a) pairs

def test_quads_crossing_one_above_the_other_keep_the_separation_in_the_downwash_metric():
    """Two quads cross, one 1 m above the other. With downwash_ratio gamma = 1 their
    references keep D = 0.6 m apart (and may cross 1 m apart, 1/3 m in the gamma = 3
    metric); with gamma = 3 (about a Crazyflie's downwash) they keep 0.6 m in the metric
    diag(1, 1, 1/3): 1.8 m vertically where one passes over the other."""
    nominal = straight(np.array([[-4.0, 0.0, 2.0], [4.0, 0.05, 3.0]]), np.array([[1.5, 0, 0], [-1.5, 0, 0]]), 6.0)
    round_metric, _, _ = fly(nominal, np.zeros((0, 3)), configured(downwash_ratio=1.0))
    downwash, modes, _ = fly(nominal, np.zeros((0, 3)), configured(downwash_ratio=3.0))
    assert separation(round_metric, 1.0).min() >= README_D - ROUND_OFF
    assert separation(round_metric, 3.0).min() < 0.45
    assert separation(downwash, 3.0).min() >= README_D - ROUND_OFF
    assert downwash[-1, 0, 0, 0] > 2.0 and downwash[-1, 1, 0, 0] < -2.0      # they passed


@pytest.mark.parametrize("diameter", [0.6, 0.9])
def test_a_crowd_keeps_the_libraries_safety_diameter_and_the_margin(diameter):
    """25 quads on a 1.3 m grid flying random waves through each other and past three
    cylinders (a seeded battery): at every tick every pair keeps the safety diameter passed
    from the library and every quad the README's margin; the accounting finds no violation."""
    start = np.array([[x, y, 2.0] for x in np.arange(5) * 1.3 for y in np.arange(5) * 1.3])
    obstacles = np.array([[-1.5, 2.6, 0.5], [6.8, 1.0, 0.4], [2.6, 6.9, 0.7]])
    for seed in range(2):
        nominal = waves(start, 4.0, seed)
        references, modes, stats = fly(nominal, obstacles, configured(separation=diameter), at_rest(nominal[0]))
        assert separation(nominal, 1.0).min() < diameter - 0.2 and clearance(nominal, obstacles).min() < 0.0
        assert separation(references, 1.0).min() >= diameter - ROUND_OFF
        assert clearance(references, obstacles).min() >= README_MARGIN - ROUND_OFF
        assert all(s["entry_violations"] == s["unresolved"] == s["accel_unresolved"] == 0 for s in stats)
        assert (modes != MODE_FREE).mean() > 0.02
        for tick, mode in zip(stats, modes[1:]):     # the tick's own account of what it did
            free = (mode == MODE_FREE).sum()
            assert (tick["free"], tick["slide"] + tick["brake"]) == (free, len(mode) - free)
            assert tick["intervening_share"] == (mode != MODE_FREE).mean()


# ------------------------------------------------------------------------- acceleration box, C4

@pytest.mark.parametrize("settings", [{}, {"max_tilt": 20.0, "thrust_use": 0.3, "descent": 0.3}],
                         ids=["defaults", "tighter"])
def test_references_accelerate_inside_the_readme_box_and_stay_c4(settings):
    """Fast waves (accelerations up to ~20 m/s^2) for four quads far apart: the references'
    accelerations stay inside the box computed from the README for the default quad (the
    settings change it), and the jets stay one C4 trajectory (each predicts the next up to the
    crackle's term, a bounded crackle)."""
    start = np.array([[0.0, 0.0, 2.0], [8.0, 0.0, 2.0], [0.0, 8.0, 2.0], [8.0, 8.0, 2.0]])
    nominal = waves(start, 4.0, seed=5, amplitude=1.2, rates=(2.0, 4.0))
    references, _, stats = fly(nominal, np.zeros((0, 3)), configured(**settings), at_rest(nominal[0]))
    assert sum(s["accel_brakes"] for s in stats) > 0                      # braked for the box
    horizontal, up, down = readme_box(**settings)
    a = references[:, :, 2]
    assert np.hypot(nominal[:, :, 2, 0], nominal[:, :, 2, 1]).max() > 2 * horizontal
    assert np.hypot(a[..., 0], a[..., 1]).max() <= horizontal + ROUND_OFF
    assert a[..., 2].max() <= up + ROUND_OFF and a[..., 2].min() >= -down - ROUND_OFF
    assert np.hypot(a[..., 0], a[..., 1]).max() > 0.8 * horizontal          # the box, not a smaller one
    for k in range(5):
        taylor = sum(references[:-1, :, m] * PERIOD ** (m - k) / math.factorial(m - k) for m in range(k, 5))
        crackle = np.abs(references[1:, :, k] - taylor).max() * math.factorial(5 - k) / PERIOD ** (5 - k)
        assert crackle < 3e4, (k, crackle)


def test_the_certifiable_speed_is_the_readmes():
    """README: a transformation faster than the brake can stop from inside the acceleration box
    (3.8 m/s at the default brake_rate 8) is noted; the brake's peak deceleration from cruise
    at v is (27/6) e^-3 brake_rate v. Half the brake rate, twice the speed."""
    assert SafetyParams().certifiable_speed(QUAD) == pytest.approx(3.8, abs=0.05)
    expected = readme_box()[0] / (4.5 * math.exp(-3.0) * 8.0)
    assert SafetyParams().certifiable_speed(QUAD) == pytest.approx(expected, rel=1e-12)
    assert SafetyParams(brake_rate=4.0).certifiable_speed(QUAD) == pytest.approx(2 * expected, rel=1e-12)


# ------------------------------------------------------------------------- the brake behind it

def dense_brake(jets, omega, seconds=3.0, dt=1.0 / 1024.0):
    """Positions ``(T, M, 3)`` of jets ``(M, 5, 3)`` braked by the chain with poles (s + omega)^4
    on (v, a, j, s), simulated with the exact step of ``dt``."""
    A = np.zeros((5, 5))
    A[:4, 1:] = np.eye(4)
    A[4, 1:] = [-omega ** 4, -4 * omega ** 3, -6 * omega ** 2, -4 * omega]
    step = scipy.linalg.expm(A * dt)
    x, positions = jets.copy(), []
    for _ in range(int(seconds / dt)):
        positions.append(x[:, 0].copy())
        x = np.einsum("ij,mjd->mid", step, x)
    return np.array(positions)


@pytest.mark.parametrize("kernels_on", [True, False], ids=["kernel", "numpy"])
def test_certificates_hold_on_a_dense_simulation_of_the_brake(kernels_on):
    """Where a pair's or a cylinder entry's certificate is >= 0, braking from there keeps the
    pair D apart in the metric and the quad the README's margin off the cylinder for the
    whole stop (simulated densely); where it is < 0, the braked component along the
    certificate's direction really comes that much inside (it is exact where it starts outside;
    from inside it is a lower bound). Sampling the stop at 1 ms misses its lowest point by
    less than 1e-4 m; 1e-3 m is allowed."""
    c = configured(downwash_ratio=2.0, brake_rate=6.0)
    rng = np.random.default_rng(11)
    jets = rng.normal(size=(400, 5, 3)) * np.array([1.0, 2.0, 6.0, 40.0, 200.0])[:, None]
    pairs = np.stack([np.arange(0, 400, 2), np.arange(1, 400, 2)], axis=1)
    cylinders = np.column_stack([jets[::2, 0, :2] + rng.normal(scale=1.2, size=(200, 2)), rng.uniform(0.2, 1.0, 200)])
    with compiled.use_kernels(kernels_on):
        g_pair, n_pair = pair_certificate(jets, pairs, c)
        g_obstacle, n_obstacle = obstacle_certificate(jets[::2], as_shape_table(cylinders), np.arange(200), c)
    assert not n_obstacle[:, 2].any()                  # a vertical cylinder's direction is horizontal
    braked = dense_brake(jets, 6.0)
    metric = np.array([1.0, 1.0, 0.5])
    gap = (braked[:, pairs[:, 0]] - braked[:, pairs[:, 1]]) * metric
    offset = braked[:, ::2, :2] - cylinders[:, :2]
    surface = np.linalg.norm(offset, axis=-1) - cylinders[:, 2] - README_MARGIN
    for g, distance, component in ((g_pair, np.linalg.norm(gap, axis=-1) - README_D,
                                    np.einsum("tmd,md->tm", gap, n_pair) - README_D),
                                   (g_obstacle, surface, np.einsum("tmd,md->tm", offset, n_obstacle[:, :2])
                                    - cylinders[:, 2] - README_MARGIN)):
        holds, inside = g >= 0, component[0] < 0
        assert 20 < holds.sum() < len(g) - 20 and (~holds & ~inside).sum() > 20
        assert distance[:, holds].min() >= -1e-9                                # safe for the whole stop
        assert np.all(component[:, ~holds].min(axis=0) >= g[~holds] - 1e-3)     # a lower bound ...
        np.testing.assert_allclose(component[:, ~holds & ~inside].min(axis=0), g[~holds & ~inside], atol=1e-3)


@pytest.mark.parametrize("kernels_on", [True, False], ids=["kernel", "numpy"])
def test_the_dip_is_exact_where_the_brakes_velocity_is_a_quadratic_or_a_line(kernels_on):
    """The braked velocity is e^-tau times a cubic in tau = omega t whose coefficients follow
    from (v, a, j, s); states whose snap (and jerk) cancel its cubic (and quadratic) term make
    it a quadratic or a line, where the roots take other branches. The certificate at pos = 0
    is minus the worst future dip: checked against a dense simulation of the brake."""
    c = configured()
    omega = 8.0
    rng = np.random.default_rng(12)
    v, a = rng.normal(size=300) * 2.0, rng.normal(size=300) * 12.0
    b0, b1 = v, a / omega + v
    line = np.arange(300) % 3 == 0                                  # b2 = b3 = 0: a line
    j = np.where(line, omega ** 2 * (b0 - 2 * b1), rng.normal(size=300) * 60.0)
    b2 = 0.5 * (j / omega ** 2 + 2 * b1 - b0)
    z = np.stack([v, a, j, -omega ** 3 * (6 * b2 - 3 * b1 + b0)], axis=1)    # b3 = 0
    jets = np.zeros((300, 5, 3))
    jets[:, 1:, 0] = z
    dip = -np.minimum(dense_brake(jets, omega)[:, :, 0].min(axis=0), 0.0)
    assert (dip > 0.01).sum() > 50 and (dip[line] > 0.01).sum() > 10
    with compiled.use_kernels(kernels_on):
        g = certificate_value(np.zeros(300), z, c)
    np.testing.assert_allclose(g, -dip, atol=1e-4)


# ------------------------------------------------------------------------- re-joining, slowing the VRB

def catch_up(behind, c, seconds):
    """Per tick, the gap (m) of a quad's reference started ``behind`` m behind its nominal
    (at rest, nothing near), filtered with constants ``c``."""
    nominal = straight(np.array([[0.0, 0.0, 2.0]]), np.zeros((1, 3)), seconds)
    x, memory, gaps = nominal[0].copy(), None, [behind]
    x[0, 0, 0] -= behind
    for k in range(1, len(nominal)):
        x, _, _, memory = filter_step(x, nominal[k - 1], nominal[k], np.zeros((0, 3)), c, memory)
        gaps.append(float(np.linalg.norm(x[0, 0] - nominal[k, 0, 0])))
    return np.array(gaps)


@pytest.mark.parametrize("rejoin_speed", [0.5, 1.0])
def test_a_held_back_reference_catches_up_at_rejoin_speed(rejoin_speed):
    """A reference held 10 m behind its nominal catches up at rejoin_speed once under way (the
    re-joining chain settles in ~4 s), and at a bounded extra speed however far behind it was:
    the peak is the same from 10 m as from 3 m, at most rejoin_speed plus what the chain (poles
    at rejoin_rate) makes of the rejoin_error it is shown (below 0.2 rejoin_error rejoin_rate
    for a step)."""
    c = configured(rejoin_speed=rejoin_speed)
    far, near = (-np.diff(catch_up(behind, c, 6.0)) / PERIOD for behind in (10.0, 3.0))
    assert far[int(5.5 / PERIOD)] == pytest.approx(rejoin_speed, rel=0.01)
    assert far.max() == pytest.approx(near.max(), rel=0.01)
    assert far.max() <= rejoin_speed + 0.5 * 0.5 * 3.0


@pytest.mark.parametrize("slow_onset, slow_distance", [(1.0, 2.0), (0.2, 0.5)])
def test_the_speed_scale_follows_the_largest_deviation(slow_onset, slow_distance):
    """docs/scenarios.md: the VRB keeps its speed while every quad is within slow_onset of its
    nominal, then is slowed over slow_distance: scale = 1 - (deviation - slow_onset) /
    slow_distance, in [0, 1]. A quad flown into a wide cylinder is held back ever more."""
    obstacles = np.array([[0.0, 0.0, 2.0]])
    nominal = straight(np.array([[-5.0, 0.0, 2.0]]), np.array([[1.0, 0.0, 0.0]]), 6.0)
    references, _, stats = fly(nominal, obstacles, configured(slow_onset=slow_onset, slow_distance=slow_distance))
    deviation = np.linalg.norm(references[1:, 0, 0] - nominal[1:, 0, 0], axis=-1)
    scale = np.array([s["speed_scale"] for s in stats])
    np.testing.assert_allclose([s["max_deviation"] for s in stats], deviation, atol=1e-12)
    np.testing.assert_allclose(scale, np.clip(1.0 - (deviation - slow_onset) / slow_distance, 0.0, 1.0), atol=1e-12)
    assert scale.min() < 0.5 and scale.max() == 1.0


# ------------------------------------------------------------------------- the system and its status

def run_filter_system(nominal, obstacles, c, source_class, times, cooperative=None):
    """A SafetyFilter fed ``nominal`` (T, N, 5, 3) tick by tick (and the ``cooperative`` mask
    (N,), if given): its (flat_reference, status) at each of ``times`` (s), in order."""
    flat = np.zeros(nominal.shape[:3] + (4,))
    flat[..., :3] = nominal
    last = len(nominal) - 1
    builder = DiagramBuilder()
    source = builder.AddSystem(source_class("nominal", flat[0].size, lambda t: flat[min(int(t / PERIOD + 1e-9), last)]))
    safety = builder.AddSystem(SafetyFilter(nominal.shape[1], c, obstacles))
    builder.Connect(source.get_output_port(), safety.get_nominal_reference_input_port())
    if cooperative is not None:
        mask = builder.AddSystem(ConstantVectorSource(np.asarray(cooperative, float)))
        builder.Connect(mask.get_output_port(), safety.get_cooperative_input_port())
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    out = []
    for t in times:
        simulator.AdvanceTo(t)
        context = safety.GetMyContextFromRoot(simulator.get_context())
        out.append((safety.get_flat_reference_output_port().Eval(context).reshape(-1, 5, 4)[..., :3].copy(),
                    safety.get_safety_status_output_port().Eval(context).copy()))
    return out


def test_the_filter_system_hands_on_each_tick_and_reports_what_it_did(time_function_source):
    """SafetyFilter in a diagram: a quad flown at a cylinder, one flying fast waves (braked
    for its acceleration), one far away. Between ticks and at a tick (before and after its
    update runs) the output is filter_step's reference of that tick; safety_status counts what
    filter_step did -- ticks, intervening ticks, sliding and braking quad-ticks, acceleration
    brakes, the deviation now and the largest, the smallest certificates -- and starts at
    speed scale 1 with no certificate yet."""
    c = configured()
    obstacles = np.array([[0.0, 0.0, 0.5]])
    nominal = np.concatenate([straight(np.array([[-3.0, 0.0, 2.0]]), np.array([[2.0, 0.0, 0.0]]), 3.0),
                              waves(np.array([[0.0, 6.0, 2.0]]), 3.0, seed=5, amplitude=1.2, rates=(2.0, 4.0)),
                              straight(np.array([[-3.0, -6.0, 2.0]]), np.array([[2.0, 0.0, 0.0]]), 3.0)], axis=1)
    nominal[0, 1] = at_rest(nominal[0, 1:2])[0]      # (a filter starts on its nominal, at rest)
    references, modes, stats = fly(nominal, obstacles, c)
    k = len(nominal) - 11
    (initial, first), (reference, status), (between, later) = run_filter_system(
        nominal, obstacles, c, time_function_source, [0.0, k * PERIOD, (k + 0.25) * PERIOD])
    assert first[STATUS["speed_scale"]] == 1.0 and first[STATUS["ticks"]] == 0
    assert np.isinf(first[[STATUS["min_obstacle_certificate"], STATUS["min_pair_certificate"]]]).all()
    np.testing.assert_array_equal(initial, nominal[0])
    np.testing.assert_array_equal(reference, references[k])          # at the tick, before its update
    np.testing.assert_array_equal(between, references[k])            # after it, until the next one
    np.testing.assert_array_equal(status, later)
    done, now = stats[:k], modes[k]
    assert status[STATUS["ticks"]] == k
    assert status[STATUS["sliding"]] == (now == MODE_SLIDE).sum()
    assert status[STATUS["braking"]] == (now == MODE_BRAKE).sum()
    assert status[STATUS["intervening_ticks"]] == (modes[1:k + 1] != MODE_FREE).any(axis=1).sum() > 10
    assert status[STATUS["slide_quad_ticks"]] == (modes[1:k + 1] == MODE_SLIDE).sum() > 0
    assert status[STATUS["brake_quad_ticks"]] == (modes[1:k + 1] == MODE_BRAKE).sum() > 0
    assert status[STATUS["acceleration_brakes"]] == sum(s["accel_brakes"] for s in done) > 0
    assert status[STATUS["deviation"]] == done[-1]["max_deviation"]
    assert status[STATUS["largest_deviation"]] == max(s["max_deviation"] for s in done) > 0.3
    assert status[STATUS["speed_scale"]] == done[-1]["speed_scale"]
    assert status[STATUS["min_obstacle_certificate"]] == min(s["min_obstacle_certificate"] for s in done)
    assert status[STATUS["min_pair_certificate"]] == min(s["min_pair_certificate"] for s in done)
    assert -ROUND_OFF <= status[STATUS["min_obstacle_certificate"]] < 0.05
    assert status[STATUS["violations"]] == 0


def test_the_filter_system_counts_every_violation_of_an_invalid_start(time_function_source):
    """Started 0.2 m from a cylinder, with a pair 0.5 m apart and a quad accelerating at twice
    the box, the system counts every tick's entry violations, unresolved certificates and
    accelerations left outside the box (while the brake sheds it) in safety_status'
    violations."""
    c = configured()
    obstacles = np.array([[0.0, 0.0, 0.5]])
    nominal = straight(np.array([[0.7, 0.0, 2.0], [4.0, 0.0, 2.0], [4.5, 0.0, 2.0], [10.0, 0.0, 2.0]]),
                       np.zeros((4, 3)), 0.25)
    nominal[:, 3, 2, 0] = 2.0 * readme_box()[0]
    _, _, stats = fly(nominal, obstacles, c)
    [(_, status)] = run_filter_system(nominal, obstacles, c, time_function_source, [0.25])
    outside_the_box = sum(s["accel_unresolved"] for s in stats)
    assert all(s["entry_violations"] == s["unresolved"] == 2 for s in stats) and outside_the_box > 0
    assert status[STATUS["violations"]] == 4 * len(stats) + outside_the_box


def test_with_a_failed_quad_the_others_keep_their_memory(time_function_source):
    """A quad marked failed (``cooperative`` 0) brakes to a stop from where its reference was (its
    jet is the brake's one-tick step applied k times: equal to round-off of those k products,
    1e-9 m here); the healthy one, flowing round
    a cylinder, gets bit for bit what filter_step gives it alone with its memory carried from
    tick to tick (the detour it remembers), not a first tick's check at every tick."""
    c = configured()
    obstacles = np.array([[0.0, 0.0, 0.5]])
    nominal = np.concatenate([straight(np.array([[-3.0, 0.0, 2.0]]), np.array([[2.0, 0.0, 0.0]]), 3.0),
                              straight(np.array([[-3.0, 5.0, 2.0]]), np.array([[2.0, 0.0, 0.0]]), 3.0)], axis=1)
    alone, modes, _ = fly(nominal[:, :1], obstacles, c)
    k = len(nominal) - 1
    [(reference, status)] = run_filter_system(nominal, obstacles, c, time_function_source, [k * PERIOD], [1.0, 0.0])
    assert modes[1:].any() and np.abs(alone[k, 0] - nominal[k, 0]).max() > 0.01
    np.testing.assert_array_equal(reference[0], alone[k, 0])
    braked = np.linalg.matrix_power(c.brake.phi_brake, k) @ nominal[0, 1]
    np.testing.assert_allclose(reference[1], braked, rtol=0, atol=1e-9)
    assert np.abs(reference[1, 0] - nominal[k, 1, 0]).max() > 1.0     # not on its nominal
    assert status[STATUS["violations"]] == 0


def test_a_mover_too_close_to_certify_is_counted_as_lost_not_braked(time_function_source):
    """A moving cylinder (here one standing still over its 1 s horizon) 0.2 m from a quad, inside
    the margin: braking cannot restore that certificate, so the quad keeps its free flow and
    each tick's entry is counted in safety_status' mover_lost (not as a violation)."""
    c = configured()
    table = as_shape_table(np.array([[0.0, 0.0, 0.5]]))
    rows = table.rows.copy()
    set_motion(rows, 0, np.zeros(3), np.zeros(3), 1.0)
    table = table.with_rows(rows)
    nominal = straight(np.array([[0.7, 0.0, 2.0], [6.0, 0.0, 2.0]]), np.zeros((2, 3)), 0.25)
    _, modes, stats = fly(nominal, table, c)
    [(_, status)] = run_filter_system(nominal, table, c, time_function_source, [0.25])
    assert all(s["mover_lost"] == 1 and s["entry_violations"] == 0 for s in stats) and not modes.any()
    assert status[STATUS["mover_lost"]] == len(stats) and status[STATUS["violations"]] == 0
