"""Checks of a scenario's start against its world: the initial formation clear of every
obstacle and inside the flight volume, the safety layer's downwash metric kept at the start,
and the VRB able to keep its formations off the volume's planes (``scenario.load_scenario``
runs them; errors name the key)."""

import math

import numpy as np

from drake_vrb.feasibility import KEYFRAME_SAMPLES
from drake_vrb.formations.generators import min_pairwise_distance
from drake_vrb.geometry.flight_volume import check_inside
from drake_vrb.geometry.movers import STATUS_SIZE, place_moving_rows
from drake_vrb.geometry.queries import distance_matrix
from drake_vrb.geometry.world import OBSTACLE
from drake_vrb.vrb.boundary_limit import formation_extent
from drake_vrb.vrb.kinematics import flat_outputs
from drake_vrb.vrb.min_snap import min_snap_vrb


def check_start(config, params, library, world, p_WQ, margin=None):
    """The start the safety layer builds on: the initial formation, at world positions ``p_WQ``
    ``(N, 3)``, clears every obstacle and keeps the safety ``margin`` (m from a quad's centre;
    default its radius plus ``safety.obstacle_margin``) inside the flight volume
    (``world``, a ``geometry.world.World``) and, with a downwash metric, keeps the safety diameter
    in it; the acceleration box fits the quad. Returns the smallest distance (m) from a quad to
    an obstacle or a boundary (inf without any); ValueError naming the key."""
    start_clearance = math.inf
    if world:
        distance = distance_matrix(world.table, p_WQ)            # (N, rows)
        groups = world.groups
        margin = params.radius + config.safety.obstacle_margin if margin is None else margin
        for k in range(distance.shape[1]):
            i = int(np.argmin(distance[:, k]))
            if groups[k] == OBSTACLE and distance[i, k] < params.radius:
                raise ValueError(f"obstacles[{_obstacle_index(config, world, k)}]: the initial formation "
                                 f"{config.initial_formation!r} at initial_vrb intersects this obstacle (quad {i} is "
                                 f"{params.radius - distance[i, k]:.3f} m inside it)")
            start_clearance = min(start_clearance, float(distance[i, k]))
        if world.volume is not None:
            try:
                check_inside(world.volume, p_WQ, margin, "flight_volume")
            except ValueError as error:
                if margin <= params.radius + config.safety.obstacle_margin:
                    raise
                raise ValueError(f"{error} (the body radius and the tracking tube of this environment: start "
                                 f"farther inside, or safety.tube: false)") from None
        if world.movers:     # the scripted movers where they start
            motion = np.array([m.scripted_motion(0.0) if m.trajectory is not None else np.zeros(12)
                               for m in world.movers] + [np.zeros(12)] * len(world.keep_outs))
            seen = np.zeros((len(world.moving), STATUS_SIZE))
            seen[:len(world.movers), 0] = [m.trajectory is not None for m in world.movers]
            rows = place_moving_rows(world.table.rows.copy(), world.first_mover, world.moving, motion, seen, 0.0, 0.0,
                                     swept=False)
            distance = distance_matrix(world.table.with_rows(rows), p_WQ)
            for k in range(world.first_mover, world.first_mover + len(world.movers)):
                i = int(np.argmin(distance[:, k]))
                if distance[i, k] < params.radius:
                    raise ValueError(f"obstacles[{_obstacle_index(config, world, k)}]: the moving obstacle starts on "
                                     f"the initial formation (quad {i} is {params.radius - distance[i, k]:.3f} m "
                                     f"inside it)")
    try:
        config.safety.acceleration_box(params)
    except ValueError as error:
        raise ValueError(f"safety: {error}") from None
    gamma = config.safety.downwash_ratio
    initial = library[config.initial_formation]
    if config.safety.enabled and gamma > 1.0 and initial.num_quads > 1:
        distance, i, j = min_pairwise_distance(initial.positions * [1.0, 1.0, 1.0 / gamma])
        separation = min(formation.safety_diameter for formation in library)
        if distance < separation:
            raise ValueError(f"safety.downwash_ratio: in the initial formation {config.initial_formation!r} quads "
                             f"{i} and {j} are {distance:.3f} m apart in the downwash metric (z / {gamma:g}); the "
                             f"safety layer needs {separation:g} m: space the layers or lower the ratio")
    return start_clearance


def check_volume(config, params, library, world):
    """The flight volume against the VRB: the boundaries' standoff (``fields.boundary_cutoff``)
    exceeds the safety margin; a teleoperated VRB starts with every slot of every formation that
    far from each plane (its boundary limiter holds it there); a keyframed one keeps every slot
    of every formation the safety margin inside the volume along its whole schedule. ValueError
    naming the key."""
    if world.volume is None or not world.boundaries:
        return
    margin = params.radius + config.safety.obstacle_margin + world.volume.margin
    standoff = config.fields.boundary_cutoff
    if standoff <= margin - world.volume.margin:
        raise ValueError(f"fields.boundary_cutoff: {standoff:g} m must exceed the safety margin "
                         f"{margin - world.volume.margin:.3f} m (body radius + safety.obstacle_margin)")
    slots = np.concatenate([formation.positions for formation in library])
    if config.operator.keyframes:
        frames = config.operator.keyframes
        trajectory = min_snap_vrb([k.time for k in frames], [k.position for k in frames], [k.euler for k in frames])
        local = np.zeros((len(slots), 5, 3))
        local[:, 0] = slots
        for t in np.linspace(frames[0].time, frames[-1].time, KEYFRAME_SAMPLES * len(frames)):
            p_WQ = flat_outputs(trajectory.jet(t), local)[:, 0, :3]
            try:
                check_inside(world.volume, p_WQ, margin - world.volume.margin, "flight_volume")
            except ValueError as error:
                raise ValueError(f"operator.keyframes: at t = {t:.3g} s a slot leaves the flight volume: {error}") \
                    from None
        return
    start = np.asarray(config.initial_vrb.position, float)
    for normal, offset in world.half_spaces():
        room = float(normal @ start - offset - formation_extent(normal, slots))
        if room < standoff - 1e-9:
            raise ValueError(f"initial_vrb.position: the formations reach {room:.3f} m from a plane of the flight "
                             f"volume (normal {np.round(normal, 3).tolist()}); the VRB keeps them fields."
                             f"boundary_cutoff = {standoff:g} m off it: start farther inside or lower "
                             f"fields.boundary_cutoff (above the margin {margin:.3f} m)")


def _obstacle_index(config, world, row):
    """The ``obstacles[]`` index of a World table row (cylinders first, then the other shapes,
    the boundaries, then the movers)."""
    still = [(i, o) for i, o in enumerate(config.obstacles) if not o.motion.given]
    order = ([i for i, o in still if o.shape == "vertical_cylinder"]
             + [i for i, o in still if o.shape != "vertical_cylinder"]
             + [None] * len(world.boundaries) + [i for i, o in enumerate(config.obstacles) if o.motion.given])
    return order[row]
