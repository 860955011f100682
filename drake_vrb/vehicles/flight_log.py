"""Figures of a session computed from what the vehicles reported: collisions and clearances from
telemetry, and how well the vehicles tracked the targets they were sent (``SwarmLink``'s log).
"""

import numpy as np

from drake_vrb.monitoring.clearance import clearance_metrics


def resample_positions(t, system_ids, positions, vehicles, period):
    """Positions of ``vehicles`` (system ids) on one time grid of ``period`` s, linearly
    interpolated from the received samples ``t`` (R,), ``system_ids`` (R,), ``positions`` (R, 3);
    the grid spans the time during which every vehicle has reported. Returns ``(grid (T,),
    positions (T, N, 3))``."""
    spans = []
    if len(vehicles) == 0:
        return np.zeros(0), np.zeros((0, 0, 3))
    for vehicle in vehicles:
        mine = t[system_ids == vehicle]
        if len(mine) < 2:
            return np.zeros(0), np.zeros((0, len(vehicles), 3))
        spans.append((mine[0], mine[-1]))
    start, end = max(s for s, _ in spans), min(e for _, e in spans)
    grid = np.arange(start, end, period) if end > start else np.zeros(0)
    out = np.empty((len(grid), len(vehicles), 3))
    for k, vehicle in enumerate(vehicles):
        mine = system_ids == vehicle
        for axis in range(3):
            out[:, k, axis] = np.interp(grid, t[mine], positions[mine, axis])
    return grid, out


def telemetry_clearances(log, vehicles, obstacles, quad_radius, period=0.05):
    """Collisions and clearances of the whole session measured from the vehicles' telemetry
    (``log``: ``SwarmLink.log_arrays()``): see ``monitoring.clearance.clearance_metrics``."""
    grid, positions = resample_positions(log["received_t"], log["received_system_id"], log["received_position"],
                                         vehicles, period)
    if len(grid) == 0:
        return {"samples": 0}
    metrics = clearance_metrics(grid, positions, obstacles, quad_radius)
    return {"samples": int(len(grid)), "collisions": metrics["collisions"],
            "obstacle_collisions": metrics["obstacle_collisions"], "quad_collisions": metrics["quad_collisions"],
            "min_separation": metrics["min_separation"], "min_obstacle_clearance": metrics["min_obstacle_clearance"]}


def tracking_errors(log, vehicles):
    """Per vehicle, the distance between each reported position and the target sent to that
    vehicle last before it (targets are held between sends): RMS and max (m) while targets were
    being sent. Includes the link's delay (a moving target is ahead of the report by speed x
    latency)."""
    out = {}
    for vehicle in vehicles:
        sent = log["sent_system_id"] == vehicle
        got = log["received_system_id"] == vehicle
        t_sent, p_sent = log["sent_t"][sent], log["sent_position"][sent]
        t_got, p_got = log["received_t"][got], log["received_position"][got]
        if len(t_sent) == 0 or len(t_got) == 0:
            continue
        during = (t_got >= t_sent[0]) & (t_got <= t_sent[-1])
        index = np.searchsorted(t_sent, t_got[during], side="right") - 1
        error = np.linalg.norm(p_got[during] - p_sent[index], axis=1)
        if error.size:
            out[str(vehicle)] = {"rms": float(np.sqrt(np.mean(error ** 2))), "max": float(error.max()),
                                 "samples": int(error.size)}
    return out
