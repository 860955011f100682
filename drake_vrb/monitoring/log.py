"""The log of a run: what ``drake-vrb simulate`` writes to ``log.npz`` and the figures computed
from it alone (so anyone can recompute a summary from the file).

``log.npz`` arrays: ``t`` (T,) s; ``positions`` (T, N, 3) flown and ``reference_positions``
(T, N, 3) world, m; ``euler`` (T, N, 3) and ``yaw`` (T, N) rad; ``reference_yaw`` (T, N);
``vrb_position`` (T, 3), ``vrb_velocity`` (T, 3), ``vrb_euler`` (T, 3), ``vrb_yaw`` (T,);
``formation_index`` (T,); ``slot_assignment`` (T, N) (slot of each quad in that formation);
``obstacles`` (K, 3) rows [x, y, radius]; ``quad_radius`` m.
"""

import pathlib

import numpy as np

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
from drake_vrb.monitoring import plots
from drake_vrb.monitoring.clearance import clearance_metrics
from drake_vrb.monitoring.visualizer import quad_edges

# Arrays of the log that are not time series.
CONSTANT_ENTRIES = ("obstacles", "quad_radius")
# Exported ports of the swarm diagram that the log is made of.
LOGGED_PORTS = ("state", "flat_reference", "vrb_jet", "formation_index", "slot_assignment")


def log_arrays(logs, obstacles, quad_radius):
    """The ``log.npz`` arrays from Drake ``VectorLog``s of :data:`LOGGED_PORTS` (a dict name ->
    log), the ``(K, 3)`` obstacles and the quad radius (m)."""
    t = logs["state"].sample_times()
    state = logs["state"].data().T.reshape(len(t), -1, STATE_SIZE)
    n = state.shape[1]
    flat = logs["flat_reference"].data().T.reshape(len(t), n, JET_SIZE, FLAT_OUTPUTS)
    vrb = logs["vrb_jet"].data().T.reshape(len(t), 2, JET_SIZE, 3)
    return {
        "t": t,
        "positions": state[:, :, POSITION],
        "euler": state[:, :, RPY],
        "yaw": state[:, :, YAW],
        "reference_positions": flat[:, :, 0, :3],
        "reference_yaw": flat[:, :, 0, FLAT_YAW],
        "vrb_position": vrb[:, VRB_POSITION, 0],
        "vrb_velocity": vrb[:, VRB_POSITION, 1],
        "vrb_euler": vrb[:, VRB_EULER, 0],
        "vrb_yaw": vrb[:, VRB_EULER, 0, EULER_YAW],
        "formation_index": logs["formation_index"].data()[0],
        "slot_assignment": logs["slot_assignment"].data().T.round().astype(int),
        "obstacles": np.asarray(obstacles, dtype=float).reshape(-1, 3),
        "quad_radius": np.float64(quad_radius),
    }


def summarize(log):
    """Summary figures of a run, computed from the arrays of ``log.npz`` only (so that anyone
    can recompute them from the file)."""
    metrics = clearance_metrics(log["t"], log["positions"], log["obstacles"], float(log["quad_radius"]))
    error = np.linalg.norm(log["positions"] - log["reference_positions"], axis=-1)
    return {
        "min_obstacle_clearance": metrics["min_obstacle_clearance"],
        "min_separation": metrics["min_separation"],
        "collisions": metrics["collisions"],
        "obstacle_collisions": metrics["obstacle_collisions"],
        "quad_collisions": metrics["quad_collisions"],
        "rms_tracking_error": float(np.sqrt(np.mean(error ** 2))) if error.size else 0.0,
        "max_tracking_error": float(error.max()) if error.size else 0.0,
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
    """The four PNGs of a run as ``{file name: write(path)}``, so the caller decides where and
    how each is written (``outputs.RunOutputs.write``); ``edges[k]`` are the neighbour edges of
    formation k. Empty for an empty log."""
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
    }


PLOT_FILES = ("obstacle_distances.png", "min_separation.png", "tracking_error.png", "top_view.png")


def write_plots(log, out_dir, safety_diameter=None, edges=None):
    """Write the PNGs of :func:`plot_writers` into ``out_dir`` (created)."""
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for name, write in plot_writers(log, safety_diameter, edges).items():
        write(out_dir / name)
