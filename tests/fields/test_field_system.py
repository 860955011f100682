"""VectorFieldSystem: fields smoothed into a C4 local reference; clearance measured on flights."""

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput
from scipy.spatial.distance import pdist

from drake_vrb.fields.field_system import VectorFieldSystem
from drake_vrb.fields.fields import (
    VectorFieldParams,
    parting_direction,
    v2_local,
    v2_obstacles,
    v3_neighbours,
)
from drake_vrb.quadrotor.params import QuadrotorParams

H = 1.0 / 64.0
QUAD_RADIUS = QuadrotorParams.drake_default().radius  # 0.225 m
# The `fields` of diagrams/paper_200_msl.yaml (dense letters, 1 m spacing).
DENSE = dict(obstacle_gain=7.0, smoothing_rate=12.0, swarm_gain=5.0)


class JetFunctionSource(LeafSystem):
    """Test helper: output ``name`` = fn(t).ravel() (no state)."""

    def __init__(self, name, size, fn):
        super().__init__()
        self._fn = fn
        self.DeclareVectorOutputPort(name, size, lambda c, o: o.SetFromVector(np.ravel(fn(c.get_time()))),
                                     prerequisites_of_calc={self.time_ticket()})


def vrb_straight_line(start, velocity, yaw):
    """VRB jet (2, 5, 3) at constant velocity and constant yaw."""
    start, velocity = np.asarray(start, float), np.asarray(velocity, float)

    def fn(t):
        jet = np.zeros((2, 5, 3))
        jet[0, 0] = start + velocity * t
        jet[0, 1] = velocity
        jet[1, 0, 2] = yaw
        return jet
    return fn


def static_slots(positions):
    positions = np.asarray(positions, float)

    def fn(t):
        jets = np.zeros((len(positions), 5, 3))
        jets[:, 0] = positions
        return jets
    return fn


def simulate_fields(slots_fn, vrb_fn, num_quads, obstacles, params, duration, period=H):
    builder = DiagramBuilder()
    slots = builder.AddSystem(JetFunctionSource("slot_targets", 15 * num_quads, slots_fn))
    vrb = builder.AddSystem(JetFunctionSource("vrb_jet", 30, vrb_fn))
    fields = builder.AddSystem(VectorFieldSystem(num_quads, obstacles, params, period=period))
    log_period = period
    builder.Connect(slots.get_output_port(), fields.GetInputPort("slot_targets"))
    builder.Connect(vrb.get_output_port(), fields.GetInputPort("vrb_jet"))
    ref_log = LogVectorOutput(fields.GetOutputPort("local_reference"), builder, log_period)
    slot_log = LogVectorOutput(slots.get_output_port(), builder, log_period)
    vrb_log = LogVectorOutput(vrb.get_output_port(), builder, log_period)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(duration)
    context = simulator.get_context()
    logs = [log.FindLog(context) for log in (ref_log, slot_log, vrb_log)]
    t = logs[0].sample_times()
    ref = logs[0].data().T.reshape(-1, num_quads, 5, 3)
    slot = logs[1].data().T.reshape(-1, num_quads, 5, 3)
    vrbs = logs[2].data().T.reshape(-1, 2, 5, 3)
    return t, ref, slot, vrbs


def world_positions(ref, vrbs):
    """(T, N, 3) world positions p_v + R_v r (yaw-only VRBs)."""
    yaw = vrbs[:, 1, 0, 2]
    c, s = np.cos(yaw), np.sin(yaw)
    r = ref[:, :, 0, :]
    x = c[:, None] * r[..., 0] - s[:, None] * r[..., 1]
    y = s[:, None] * r[..., 0] + c[:, None] * r[..., 1]
    return vrbs[:, None, 0, 0, :] + np.stack([x, y, r[..., 2]], axis=-1)


# ---------------------------------------------------------------------------- the system

def test_free_space_reference_equals_slot_targets_exactly():
    n = 6
    base = np.array([[1.2 * k, 0.0, 0.0] for k in range(n)])

    def slots(t):  # moving, rotating slots with non-trivial derivatives, always >= 1 m apart
        jets = np.zeros((n, 5, 3))
        w = 0.7
        for order in range(5):
            phase = order * np.pi / 2
            jets[:, order, 0] = (base[:, 0] * (w ** order) * np.cos(w * t + phase) if order
                                 else base[:, 0] * np.cos(w * t))
            jets[:, order, 1] = (base[:, 0] * (w ** order) * np.sin(w * t + phase) if order
                                 else base[:, 0] * np.sin(w * t))
        jets[:, 0, 2] = 0.3
        return jets

    obstacles = np.array([[40.0, 40.0, 1.0]])  # far outside every cut-off
    t, ref, slot, _ = simulate_fields(slots, vrb_straight_line([0, 0, 1.5], [0.8, 0.3, 0.0], 0.4),
                                      n, obstacles, VectorFieldParams(), 3.0)
    assert len(t) > 100
    np.testing.assert_allclose(ref, slot, rtol=0, atol=1e-12)


def test_obstacle_on_slot_path_keeps_clearance_and_formation_relaxes_back():
    """A yawed VRB flies a 3-quad line past a cylinder that sits exactly on quad 1's slot path."""
    yaw = 0.5
    heading = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    slots_local = np.array([[0.0, -1.2, 0.0], [0.0, 0.0, 0.0], [0.0, 1.2, 0.0]])
    start = np.array([0.0, 0.0, 1.5])
    speed = 1.0
    obstacle = np.array([[*(start + 5.0 * heading)[:2], 0.4]])  # on quad 1's straight path
    params = VectorFieldParams()
    duration = 20.0
    t, ref, slot, vrbs = simulate_fields(static_slots(slots_local),
                                         vrb_straight_line(start, speed * heading, yaw), 3,
                                         obstacle, params, duration, period=1.0 / 256.0)
    world = world_positions(ref, vrbs)
    clearance = np.hypot(world[..., 0] - obstacle[0, 0], world[..., 1] - obstacle[0, 1]) - obstacle[0, 2]
    # without the field quad 1 would fly through the cylinder's axis
    free_world = world_positions(slot, vrbs)
    free_clearance = np.hypot(free_world[:, 1, 0] - obstacle[0, 0], free_world[:, 1, 1] - obstacle[0, 1]) - 0.4
    assert free_clearance.min() < -0.39
    assert clearance.min() >= QUAD_RADIUS + 0.2, f"min clearance {clearance.min():.3f} m"
    deviation = np.linalg.norm(ref[:, :, 0] - slot[:, :, 0], axis=-1)
    assert deviation[:, 1].max() > 0.5  # it really deformed
    # ... and relaxed back once past (the VRB passed the obstacle at t = 5 s)
    assert deviation[-1].max() < 0.01, deviation[-1]
    # the reference jet is consistent: central differences of order k match order k+1 and
    # integrating order k+1 (trapezoid) reproduces order k (both errors shrink as period^2)
    dt = t[1] - t[0]
    for k in range(4):
        fd = (ref[2:, :, k] - ref[:-2, :, k]) / (2 * dt)
        scale = np.abs(ref[:, :, k + 1]).max()
        assert scale > 1e-3
        err = np.abs(fd - ref[1:-1, :, k + 1]).max()
        assert err < 0.01 * scale, (k, err, scale)
        integral = ref[0, :, k] + np.concatenate(
            [np.zeros((1, 3, 3)), np.cumsum(0.5 * dt * (ref[1:, :, k + 1] + ref[:-1, :, k + 1]), axis=0)])
        assert np.abs(integral - ref[:, :, k]).max() < 0.005 * np.abs(ref[:, :, k]).max(), k


def test_head_on_slot_does_not_stall_in_front_of_obstacle():
    """Slot path through the cylinder AXIS: the swirl term slides the quad around it."""
    params = VectorFieldParams()
    obstacle = np.array([[5.0, 0.0, 0.5]])
    t, ref, slot, vrbs = simulate_fields(static_slots([[0.0, 0.0, 0.0]]),
                                         vrb_straight_line([0, 0, 1.5], [1.0, 0, 0], 0.0), 1,
                                         obstacle, params, 16.0)
    world = world_positions(ref, vrbs)
    clearance = np.hypot(world[:, 0, 0] - 5.0, world[:, 0, 1]) - 0.5
    assert clearance.min() >= QUAD_RADIUS + 0.2, clearance.min()
    assert world[-1, 0, 0] > 10.0 and np.abs(ref[-1, 0, 0]).max() < 0.05


def test_v3_keeps_forced_close_slots_apart():
    slots_local = np.array([[0.0, -0.05, 0.0], [0.0, 0.05, 0.0], [3.0, 0.0, 0.0]])
    vrb = vrb_straight_line([0, 0, 1.5], [0.5, 0, 0], 0.0)
    separation = {}
    for gain in (VectorFieldParams().swarm_gain, 0.0):
        params = VectorFieldParams(swarm_gain=gain)
        _, ref, slot, _ = simulate_fields(static_slots(slots_local), vrb, 3, None, params, 8.0)
        separation[gain] = np.linalg.norm(ref[:, 0, 0] - ref[:, 1, 0], axis=-1)
        np.testing.assert_allclose(ref[:, 2], slot[:, 2], atol=1e-12)  # the far quad is untouched
    with_v3 = separation[VectorFieldParams().swarm_gain]
    assert np.allclose(separation[0.0], 0.1)
    assert with_v3[-1] >= 2 * QUAD_RADIUS + 0.05, with_v3[-1]
    assert with_v3[-1] <= VectorFieldParams().swarm_cutoff


def test_parting_sends_each_quad_round_its_own_side():
    params = VectorFieldParams()
    obstacle = np.array([[0.0, 0.0, 0.5]])
    velocity = np.array([[1.0, 0.0, 0.0]] * 3)  # flying +x at the obstacle
    p = np.array([[-1.5, 0.3, 0.0], [-1.5, -0.3, 0.0], [-1.5, 0.0, 0.0]])
    parted = v2_obstacles(p, obstacle, params, velocity)
    assert parted[0, 1] > 0.3 and parted[1, 1] < -0.3  # each goes further out on its own side
    assert parted[2, 1] > 0.3  # exactly head-on: a definite side (clockwise), no stall
    at_rest = v2_obstacles(p, obstacle, params)
    assert at_rest[0, 1] < 0 and at_rest[1, 1] < 0  # at rest: counter-clockwise, both the same way
    # same radial part; the side turns smoothly (continuous in the lateral offset)
    np.testing.assert_allclose(np.einsum("nd,nd->n", parted[:, :2], p[:, :2]),
                               np.einsum("nd,nd->n", at_rest[:, :2], p[:, :2]), rtol=1e-12)
    lateral = np.linspace(-1.0, 1.0, 2001)
    sweep = np.stack([np.full_like(lateral, -1.5), lateral, np.zeros_like(lateral)], axis=1)
    field = v2_obstacles(sweep, obstacle, params, np.tile([1.0, 0.0, 0.0], (len(lateral), 1)))
    assert np.abs(np.diff(field, axis=0)).max() < 0.02
    # the sense follows the quad's own velocity: flying -x flips it
    turn = parting_direction((p[:, None, :2] - obstacle[None, :, :2]), -velocity, params)
    assert turn[0, 0] > 0 and turn[1, 0] < 0


def test_v2_uses_the_nearer_of_flow_and_reference():
    params = VectorFieldParams()
    obstacle = np.array([[0.0, 0.0, 0.5]])
    flow = np.array([[-4.0, 0.0, 0.0]])           # beyond the cut-off: no field from the flow
    assert np.all(v2_obstacles(flow, obstacle, params) == 0.0)
    lagging = np.array([[-1.0, 0.0, 0.0]])        # the reference still inside the shell
    field = v2_obstacles(flow, obstacle, params, p_reference=lagging)
    np.testing.assert_allclose(field[0, 0], -params.obstacle_gain)  # pushed off, along the reference's offset
    np.testing.assert_array_equal(v2_obstacles(lagging, obstacle, params, p_reference=flow), field)


def test_guard_repels_pairs_whose_smoothed_references_are_close():
    params = VectorFieldParams(**DENSE)
    r = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])  # flows at formation spacing
    pairs = np.array([[0, 1]])
    assert np.all(v3_neighbours(r, pairs, params) == 0.0)
    np.testing.assert_array_equal(v3_neighbours(r, pairs, params, r_smoothed=r), 0.0)
    lagging = np.array([[0.0, 0.0, 0.0], [0.0, 0.45, 0.0]])  # the references are about to touch
    field = v3_neighbours(r, pairs, params, r_smoothed=lagging)
    np.testing.assert_allclose(field[0], [-params.swarm_gain, 0.0, 0.0], atol=1e-12)  # along the flows' offset
    np.testing.assert_allclose(field[1], -field[0])  # action = reaction


def test_free_space_exact_with_dense_options():
    """Parting and the reference guard act only near obstacles / close references: a formation at 1 m
    spacing flown past a distant obstacle gives the slot targets bit for bit."""
    slots = np.array([[x, y, 0.0] for x in range(3) for y in range(3)], float)
    obstacles = np.array([[40.0, 40.0, 1.0]])
    t, ref, slot, _ = simulate_fields(static_slots(slots), vrb_straight_line([0, 0, 1.5], [1.0, 0.5, 0], 0.3),
                                      len(slots), obstacles, VectorFieldParams(**DENSE), 2.0)
    np.testing.assert_array_equal(ref, slot)


def dense_block_through_obstacle(params):
    """A 5 x 13 block of slots at 1 m spacing (a letter's stroke) flown at 1.6 m/s through a
    1.5 m cylinder just off its centre line. Returns (min clearance of the quad bodies to the
    cylinder, min centre-to-centre separation, max final deviation from the slots), all m."""
    xs, ys = np.meshgrid(np.arange(5.0), np.arange(-6.0, 7.0), indexing="ij")
    slots = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)
    obstacle = np.array([[-6.0, -0.2, 1.5]])
    t, ref, slot, vrbs = simulate_fields(static_slots(slots), vrb_straight_line([-20, 0, 1.5], [1.6, 0, 0], 0.0),
                                         len(slots), obstacle, params, 24.0)
    world = world_positions(ref, vrbs)
    clearance = np.hypot(world[..., 0] - obstacle[0, 0], world[..., 1] - obstacle[0, 1]) - obstacle[0, 2] - QUAD_RADIUS
    separation = min(pdist(world[k]).min() for k in range(len(t)))
    return clearance.min(), separation, np.linalg.norm(ref[-1, :, 0] - slot[-1, :, 0], axis=-1).max()


def test_dense_block_keeps_obstacle_clearance_and_separation():
    """Parting keeps a real margin to the cylinder, and the block relaxes back; the stiffer
    DENSE fields also keep the references apart (the fields alone are no guarantee: the
    safety layer is); the paper's purely radial V2 bulldozes quads through the cylinder."""
    for params in (VectorFieldParams(), VectorFieldParams(**DENSE)):
        clearance, separation, final = dense_block_through_obstacle(params)
        assert clearance > 0.6, clearance                       # measured 0.71 m (defaults), 0.90 m
        assert final < 0.05, final                              # relaxed back to the slots
    assert separation > 2 * QUAD_RADIUS + 0.1, separation       # measured 0.65 m
    radial_clearance, _, _ = dense_block_through_obstacle(VectorFieldParams(obstacle_swirl=0.0))
    assert radial_clearance < 0.0, radial_clearance             # measured -0.31 m


def test_system_fields_equal_the_pure_functions_bit_for_bit():
    """VectorFieldSystem.fields skips quads out of every obstacle's reach, pairs beyond the
    cut-off and unchanged neighbour lists; over a deforming dense block partly inside two
    cylinders' reach (yawed, turning VRB, moving slots) it must give exactly v2_local +
    v3_neighbours over ALL pairs."""
    params = VectorFieldParams(**DENSE)
    xs, ys = np.meshgrid(np.arange(12.0), np.arange(-5.0, 6.0), indexing="ij")
    slots = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)
    n = len(slots)
    obstacles = np.array([[-3.0, 2.0, 1.5], [9.0, -14.0, 2.0]])
    system = VectorFieldSystem(n, obstacles, params, period=H)
    rng = np.random.default_rng(7)
    i, j = np.triu_indices(n, k=1)
    all_pairs = np.stack([i, j], axis=1)
    z = rng.uniform(-0.3, 0.3, (n, 3))
    e = rng.uniform(-0.3, 0.3, (n, 3))
    slot_velocities = np.tile([0.2, -0.1, 0.0], (n, 1))
    counts = []
    for step in range(40):
        vrb = np.zeros((2, 5, 3))
        vrb[0, 0] = [-30.0 + 1.0 * step, 0.5, 3.0]  # from out of reach into the block
        vrb[0, 1] = [1.6, 0.1, 0.0]
        vrb[1, 0, 2] = 0.3 + 0.01 * step
        vrb[1, 1, 2] = 0.64
        z += rng.normal(scale=0.01, size=z.shape)
        e += rng.normal(scale=0.01, size=e.shape)
        got = system.fields(slots, z, vrb, e, slot_velocities)
        rotation = _rotation_zyx(vrb[1, 0])
        r = slots + z
        yaw_rate = vrb[1, 1, 2]
        local = slot_velocities + yaw_rate * np.stack([-r[:, 1], r[:, 0], np.zeros(n)], axis=1)
        velocity = vrb[0, 1] + local @ rotation.T
        v2 = v2_local(r, vrb[0, 0], rotation, obstacles, params, velocity, slots + e)
        expected = v2 + v3_neighbours(r, all_pairs, params, slots + e)
        np.testing.assert_array_equal(got, expected)
        counts.append((np.count_nonzero(np.any(v2 != 0, axis=1)), np.count_nonzero(np.any(expected - v2 != 0, axis=1))))
    counts = np.array(counts)
    # the case is non-trivial: some quads inside an obstacle's reach, others not; V3 active
    assert 0 < counts[:, 0].max() < n and counts[:, 1].max() > 0 and counts[:, 0].min() == 0


def _rotation_zyx(euler):
    from pydrake.math import RollPitchYaw
    return RollPitchYaw(euler).ToRotationMatrix().matrix()
