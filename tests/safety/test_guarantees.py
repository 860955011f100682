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

import math

import numpy as np
import pytest
import scipy.linalg
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from scipy.spatial.distance import pdist

from drake_vrb.math import compiled
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.safety.certificates import obstacle_certificate, pair_certificate
from drake_vrb.safety.filter import STATUS, SafetyFilter, SafetyParams, safety_constants
from drake_vrb.safety.step import MODE_FREE, filter_step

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
    assert all(s["entry_violations"] == s["unresolved"] == 0 for s in stats)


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
    references, _, _ = fly(nominal, np.zeros((0, 3)), configured(**settings), at_rest(nominal[0]))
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
        g_obstacle, n_obstacle = obstacle_certificate(jets[::2], cylinders, c)
    braked = dense_brake(jets, 6.0)
    metric = np.array([1.0, 1.0, 0.5])
    gap = (braked[:, pairs[:, 0]] - braked[:, pairs[:, 1]]) * metric
    surface = np.linalg.norm(braked[:, ::2, :2] - cylinders[:, :2], axis=-1) - cylinders[:, 2] - README_MARGIN
    for g, distance, component in ((g_pair, np.linalg.norm(gap, axis=-1) - README_D,
                                    np.einsum("tmd,md->tm", gap, n_pair) - README_D),
                                   (g_obstacle, surface, np.einsum("tmd,md->tm", braked[:, ::2, :2] - cylinders[:, :2],
                                                                   n_obstacle) - cylinders[:, 2] - README_MARGIN)):
        holds, inside = g >= 0, component[0] < 0
        assert 20 < holds.sum() < len(g) - 20 and (~holds & ~inside).sum() > 20
        assert distance[:, holds].min() >= -1e-9                                # safe for the whole stop
        assert np.all(component[:, ~holds].min(axis=0) >= g[~holds] - 1e-3)     # a lower bound ...
        np.testing.assert_allclose(component[:, ~holds & ~inside].min(axis=0), g[~holds & ~inside], atol=1e-3)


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

def test_the_filter_system_reports_what_it_did(time_function_source):
    """SafetyFilter in a diagram, a quad flown at a cylinder: the references it outputs are
    filter_step's, and safety_status counts what happened -- ticks, ticks and quad-ticks of
    intervention, the largest deviation, the smallest certificates (>= 0), no violations."""
    c = configured()
    obstacles = np.array([[0.0, 0.0, 0.5]])
    nominal = straight(np.array([[-3.0, 0.0, 2.0], [-3.0, 2.0, 2.0]]), np.array([[2.0, 0.0, 0.0], [2.0, 0, 0]]), 3.0)
    flat = np.zeros(nominal.shape[:3] + (4,))
    flat[..., :3] = nominal
    ticks = len(nominal) - 1

    def at(t):
        return flat[min(int(round(t / PERIOD)), ticks)]

    builder = DiagramBuilder()
    source = builder.AddSystem(time_function_source("nominal", flat[0].size, at))
    safety = builder.AddSystem(SafetyFilter(2, c, obstacles))
    builder.Connect(source.get_output_port(), safety.get_nominal_reference_input_port())
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(ticks * PERIOD)
    context = safety.GetMyContextFromRoot(simulator.get_context())
    status = safety.get_safety_status_output_port().Eval(context)
    output = safety.get_flat_reference_output_port().Eval(context).reshape(2, 5, 4)
    references, modes, stats = fly(nominal, obstacles, c)
    np.testing.assert_array_equal(output[..., :3], references[-1])
    assert status[STATUS["ticks"]] == ticks
    assert status[STATUS["intervening_ticks"]] == (modes[1:] != MODE_FREE).any(axis=1).sum() > 10
    assert status[STATUS["slide_quad_ticks"]] + status[STATUS["brake_quad_ticks"]] == (modes != MODE_FREE).sum()
    assert status[STATUS["largest_deviation"]] == pytest.approx(max(s["max_deviation"] for s in stats), abs=1e-12)
    assert status[STATUS["largest_deviation"]] > 0.3
    assert 0 <= status[STATUS["min_obstacle_certificate"]] < 0.05
    assert status[STATUS["violations"]] == 0
    assert status[STATUS["speed_scale"]] == stats[-1]["speed_scale"]
