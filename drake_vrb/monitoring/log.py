"""The log of a run: what ``drake-vrb simulate`` writes to ``log.npz`` and the figures computed
from it alone (so anyone can recompute a summary from the file).

``log.npz`` arrays: ``t`` (T,) s; ``positions`` (T, N, 3) flown (true), ``estimated_positions``
(T, N, 3) what the controller was told (the estimate; the true positions where it reads the
true state) and ``reference_positions`` (T, N, 3), world, m; ``euler`` (T, N, 3) and ``yaw``
(T, N) rad; ``reference_yaw`` (T, N);
``vrb_position`` (T, 3), ``vrb_velocity`` (T, 3), ``vrb_euler`` (T, 3), ``vrb_yaw`` (T,);
``formation_index`` (T,); ``slot_assignment`` (T, N) int32 (slot of each quad in that
formation); ``obstacles`` (K, 3) rows [x, y, radius] of the vertical cylinders and, with other
shapes or a flight volume, their packed table ``shape_rows`` ... ``shape_names``
(``geometry.world.World.log_arrays``); ``quad_radius`` m; with the safety layer
``safety_status`` (T, 13) (``safety.filter.STATUS_NAMES``) and ``safety_limits`` (5,): its
separation D and cylinder margin (m) and the separation metric's diagonal.

Every float is float64, as simulated: float32 would halve the file but round the positions of
a 100 m wide show to a few micrometres, coarser than the summary figures are compared at.
Large swarms keep the file bounded by sampling less often instead (``log.period``, chosen by
swarm size unless set: :func:`automatic_log_period`). A sample holds 10 floats and one int32
per quad (84 bytes; 3 floats more when the controller reads an estimate), so memory and file
grow linearly with N x samples (``log.npz`` is compressed on top).
"""

import math
import pathlib

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from drake_vrb.geometry.world import LOG_ENTRIES as SHAPE_LOG_ENTRIES
from drake_vrb.geometry.world import moving_from_log, shapes_from_log
from drake_vrb.math.layouts import (
    EULER_YAW,
    FLAT_OUTPUTS,
    FLAT_YAW,
    JET_SIZE,
    POSITION,
    RPY,
    STATE_SIZE,
    VRB_EULER,
    VRB_POSITION,
    YAW,
)
from drake_vrb.math.ports import vector_view
from drake_vrb.monitoring import plots
from drake_vrb.monitoring.clearance import clearance_metrics
from drake_vrb.monitoring.visualizer import quad_edges
from drake_vrb.safety.filter import STATUS_NAMES

# Arrays of the log that are not time series.
CONSTANT_ENTRIES = ("obstacles", "quad_radius", "safety_limits", *SHAPE_LOG_ENTRIES, "fault_quads", "fault_times",
                    "fault_kinds", "fault_detections")
# Exported ports of the swarm diagram that the log is made of (SwarmLogger's inputs).
LOGGED_PORTS = ("state", "flat_reference", "vrb_jet", "formation_index", "slot_assignment")
# Percentile of the tracking and estimation errors reported beside their RMS.
ERROR_PERCENTILE = 99.9
# Bytes of one log sample per quad (SwarmLogger: 10 float64 + 1 int32).
LOG_BYTES_PER_QUAD = 84
# The automatic log period keeps the log at most this large per simulated second.
LOG_BYTES_PER_SECOND = 3e6
BASE_LOG_PERIOD = 1.0 / 32.0


def automatic_log_period(num_quads, planning_period, budget=LOG_BYTES_PER_SECOND):
    """The default ``log.period`` (s): ``BASE_LOG_PERIOD`` doubled until a log of ``num_quads``
    quads stays within ``budget`` bytes per simulated second (1/32 s up to 1100 quads, 1/4 s
    for 5000, 1/2 s for 10000: 100 MB for a minute of 5000 quads before compression), never
    below ``planning_period``. Powers of two keep it a whole multiple of the binary-fraction
    planning periods."""
    period = BASE_LOG_PERIOD
    while num_quads * LOG_BYTES_PER_QUAD / period > budget:
        period *= 2.0
    return max(period, planning_period * math.ceil(period / planning_period - 1e-9))


class SwarmLogger(LeafSystem):
    """Records the swarm's log (the arrays of ``log.npz``, module docstring) every ``period``.

    .. pydrake_system::

        name: SwarmLogger
        input_ports:
        - state
        - flat_reference
        - vrb_jet
        - formation_index
        - slot_assignment
        - safety_status
        - estimated_state

    ``state`` (12N), ``flat_reference`` (20N), ``vrb_jet`` (30), ``formation_index`` (1) and
    ``slot_assignment`` (N) are the swarm diagram's exported ports of the same names
    (:data:`LOGGED_PORTS`); ``safety_status`` (13) the SafetyFilter's STATUS_NAMES, logged as
    ``safety_status`` (T, 13) when connected (a run without the safety layer leaves it free);
    ``estimated_state`` (12N) the state the controller reads, logged as ``estimated_positions``
    when connected (else those are the true positions).
    A periodic publish (offset 0, as Drake's ``LogVectorOutput``) copies only what the log
    keeps (positions, Euler angles, reference positions and yaws, the VRB pose and velocity,
    the formation and the slot assignment: 84 bytes per quad) into a log held, as Drake's log
    sinks hold theirs, in a cache entry of the context. :meth:`arrays` gives the ``log.npz`` arrays.
    """

    def __init__(self, num_quads, period):
        super().__init__()
        self.num_quads = n = int(num_quads)
        self.period = float(period)
        self._ports = {
            "state": self.DeclareVectorInputPort("state", STATE_SIZE * n),
            "flat_reference": self.DeclareVectorInputPort("flat_reference", JET_SIZE * FLAT_OUTPUTS * n),
            "vrb_jet": self.DeclareVectorInputPort("vrb_jet", 2 * JET_SIZE * 3),
            "formation_index": self.DeclareVectorInputPort("formation_index", 1),
            "slot_assignment": self.DeclareVectorInputPort("slot_assignment", n),
            "safety_status": self.DeclareVectorInputPort("safety_status", len(STATUS_NAMES)),
            "estimated_state": self.DeclareVectorInputPort("estimated_state", STATE_SIZE * n),
        }
        self._log = self.DeclareCacheEntry(
            "log samples", ValueProducer(allocate=lambda: AbstractValue.Make([]), calc=lambda context, value: None),
            {self.nothing_ticket()})
        self.DeclarePeriodicPublishEvent(self.period, 0.0, self._record)

    def get_state_input_port(self):
        return self._ports["state"]

    def get_flat_reference_input_port(self):
        return self._ports["flat_reference"]

    def get_vrb_jet_input_port(self):
        return self._ports["vrb_jet"]

    def get_formation_index_input_port(self):
        return self._ports["formation_index"]

    def get_slot_assignment_input_port(self):
        return self._ports["slot_assignment"]

    def get_safety_status_input_port(self):
        return self._ports["safety_status"]

    def get_estimated_state_input_port(self):
        return self._ports["estimated_state"]

    def _samples(self, context):
        return self._log.get_mutable_cache_entry_value(context).GetMutableValueOrThrow()

    def _record(self, context):
        n = self.num_quads
        state = vector_view(self._ports["state"], context).reshape(n, STATE_SIZE)
        flat = vector_view(self._ports["flat_reference"], context).reshape(n, JET_SIZE * FLAT_OUTPUTS)
        self._samples(context).append((
            context.get_time(), state[:, :6].copy(), flat[:, :FLAT_OUTPUTS].copy(),
            self._ports["vrb_jet"].Eval(context), self._ports["formation_index"].Eval(context)[0],
            vector_view(self._ports["slot_assignment"], context).round().astype(np.int32),
            safety.Eval(context) if (safety := self._ports["safety_status"]).HasValue(context) else None,
            vector_view(estimate, context).reshape(n, STATE_SIZE)[:, POSITION].copy()
            if (estimate := self._ports["estimated_state"]).HasValue(context) else None))

    def arrays(self, context, obstacles, quad_radius, safety_limits=None):
        """The ``log.npz`` arrays recorded in ``context`` so far, with the ``(K, 3)`` obstacles,
        the quad radius (m) and, with the safety layer, its ``safety_limits`` ``(5,)``: the
        separation D (m), the cylinder margin (m) and the separation metric's diagonal."""
        samples = self._samples(context)
        n = self.num_quads
        t = np.array([s[0] for s in samples])
        pose = np.array([s[1] for s in samples]).reshape(len(t), n, 6)
        reference = np.array([s[2] for s in samples]).reshape(len(t), n, FLAT_OUTPUTS)
        vrb = np.array([s[3] for s in samples]).reshape(len(t), 2, JET_SIZE, 3)
        positions = pose[:, :, POSITION]
        arrays = {
            "t": t,
            "positions": positions,
            "estimated_positions": np.array([s[7] for s in samples]).reshape(len(t), n, 3)
            if samples and samples[0][7] is not None else positions.copy(),
            "euler": pose[:, :, RPY],
            "yaw": pose[:, :, YAW],
            "reference_positions": reference[:, :, :3],
            "reference_yaw": reference[:, :, FLAT_YAW],
            "vrb_position": vrb[:, VRB_POSITION, 0],
            "vrb_velocity": vrb[:, VRB_POSITION, 1],
            "vrb_euler": vrb[:, VRB_EULER, 0],
            "vrb_yaw": vrb[:, VRB_EULER, 0, EULER_YAW],
            "formation_index": np.array([s[4] for s in samples]),
            "slot_assignment": np.array([s[5] for s in samples], dtype=np.int32).reshape(len(t), n),
            "obstacles": np.asarray(obstacles, dtype=float).reshape(-1, 3),
            "quad_radius": np.float64(quad_radius),
        }
        if samples and samples[0][6] is not None:
            arrays["safety_status"] = np.array([s[6] for s in samples]).reshape(len(t), len(STATUS_NAMES))
            arrays["safety_limits"] = np.asarray(safety_limits, dtype=float)
        return arrays


def summarize(log, separation_metric=(1.0, 1.0, 1.0)):
    """Summary figures of a run, computed from the arrays of ``log.npz`` only (so that anyone
    can recompute them from the file). The references' figures are the safety layer's
    guarantee, measured: ``reference_min_separation`` (m, centre to centre in the separation
    metric ``diag(separation_metric)``) and ``reference_min_obstacle_distance`` (m, centre to
    obstacle surface) and ``reference_min_volume_distance`` (m, centre to the nearest boundary of
    the flight volume)."""
    shapes = shapes_from_log(log)
    moving = moving_from_log(log, shapes)
    metrics = clearance_metrics(log["t"], log["positions"], log["obstacles"], float(log["quad_radius"]), shapes,
                                moving)
    references = clearance_metrics(log["t"], log["reference_positions"] * np.asarray(separation_metric),
                                   log["obstacles"], 0.0)
    reference_obstacle, reference_volume = references["min_obstacle_clearance"], np.inf
    if shapes is not None:      # (in world metres: the separation metric is for pairs only)
        reference_shapes = clearance_metrics(log["t"], log["reference_positions"], np.zeros((0, 3)), 0.0, shapes,
                                             moving)
        reference_obstacle = min(reference_obstacle, reference_shapes["min_obstacle_clearance"])
        reference_volume = reference_shapes["min_volume_clearance"]
    error = np.linalg.norm(log["positions"] - log["reference_positions"], axis=-1)
    estimation = np.linalg.norm(log["estimated_positions"] - log["positions"], axis=-1)
    return {
        "min_obstacle_clearance": metrics["min_obstacle_clearance"],
        "min_separation": metrics["min_separation"],
        "min_volume_clearance": metrics["min_volume_clearance"],
        "collisions": metrics["collisions"],
        "obstacle_collisions": metrics["obstacle_collisions"],
        "quad_collisions": metrics["quad_collisions"],
        "ground_contacts": metrics["ground_contacts"],
        "fence_breaches": metrics["fence_breaches"],
        "reference_min_separation": references["min_separation"],
        "reference_min_obstacle_distance": reference_obstacle,
        "reference_min_volume_distance": reference_volume,
        "rms_tracking_error": float(np.sqrt(np.mean(error ** 2))) if error.size else 0.0,
        "max_tracking_error": float(error.max()) if error.size else 0.0,
        "tracking_error_p999": float(np.percentile(error, ERROR_PERCENTILE)) if error.size else 0.0,
        "rms_estimation_error": float(np.sqrt(np.mean(estimation ** 2))) if estimation.size else 0.0,
        "estimation_error_p999": float(np.percentile(estimation, ERROR_PERCENTILE)) if estimation.size else 0.0,
        "log_samples": int(len(log["t"])),
    }


def finite_prefix(log):
    """The log up to (not including) the first sample where any quad's state is not finite."""
    bad = ~np.all(np.isfinite(log["positions"]), axis=(1, 2))
    if not bad.any():
        return log
    end = int(np.argmax(bad))
    return {key: value if key in CONSTANT_ENTRIES else value[:end] for key, value in log.items()}


def json_safe(value):
    """Strict JSON has no Infinity or NaN: such numbers (e.g. the clearance of a run without
    obstacles) are written as null."""
    if isinstance(value, dict):
        return {key: json_safe(entry) for key, entry in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(entry) for entry in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def plot_writers(log, safety_diameter=None, edges=None):
    """The PNGs of a run as ``{file name: write(path)}`` (``safety.png`` with the safety
    layer), so the caller decides where and how each is written (``outputs.RunOutputs.write``);
    ``edges[k]`` are the neighbour edges of formation k. Empty for an empty log."""
    t, positions, quad_radius = log["t"], log["positions"], float(log["quad_radius"])
    if len(t) == 0:
        return {}
    metrics = clearance_metrics(t, positions, log["obstacles"], quad_radius)
    edges_at = None
    if edges is not None:
        def edges_at(k):
            return quad_edges(edges[int(round(log["formation_index"][k]))], log["slot_assignment"][k])
    return {
        "obstacle_distances.png": lambda path: plots.plot_obstacle_distances(
            t, positions, log["obstacles"], quad_radius, path),
        "min_separation.png": lambda path: plots.plot_min_separation(
            t, metrics["separation_series"], quad_radius, path, safety_diameter=safety_diameter),
        "tracking_error.png": lambda path: plots.plot_tracking_error(
            t, positions, log["reference_positions"], path),
        "top_view.png": lambda path: plots.plot_top_view_montage(
            t, positions, log["obstacles"], quad_radius, path, vrb_position=log["vrb_position"],
            edges_at=edges_at),
        **({"safety.png": lambda path: plots.plot_safety(
            t, log["safety_status"], log["reference_positions"], log["obstacles"], log["safety_limits"], path)}
           if "safety_status" in log else {}),
    }


PLOT_FILES = ("obstacle_distances.png", "min_separation.png", "tracking_error.png", "top_view.png", "safety.png")


def write_plots(log, out_dir, safety_diameter=None, edges=None):
    """Write the PNGs of :func:`plot_writers` into ``out_dir`` (created)."""
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for name, write in plot_writers(log, safety_diameter, edges).items():
        write(out_dir / name)
