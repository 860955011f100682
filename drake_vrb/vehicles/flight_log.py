"""What a session's link recorded and the figures computed from it: link statistics, the log of
targets sent and positions received (``link_log.npz``), collisions and clearances from
telemetry, and how well the vehicles tracked the targets they were sent.
"""

import dataclasses

import numpy as np

from drake_vrb.monitoring.clearance import clearance_metrics


def link_statistics(link):
    """Per vehicle (``link``: a ``SwarmLink``): messages received and lost (sequence gaps),
    bytes, message rate, targets sent, TIMESYNC round trips, mode, arming, last status texts."""
    elapsed = max(link.clock() - link.start, 1e-9)
    out = {}
    for system_id, record in sorted(link.vehicles.items()):
        trips = np.array(record.round_trips)
        out[str(system_id)] = {
            "messages_received": record.received, "messages_lost": record.lost,
            "loss_fraction": record.lost / max(record.received + record.lost, 1),
            "messages_per_second": record.received / elapsed, "bytes_received": record.bytes,
            "targets_sent": record.targets_sent,
            "round_trip_median_s": float(np.median(trips)) if trips.size else None,
            "round_trip_max_s": float(trips.max()) if trips.size else None,
            "mode": record.mode, "armed": record.armed,
            "status_texts": [text for _, _, text in record.texts[-20:]],
        }
    return out


def socket_counters(link):
    """Traffic and signing counters of each of the link's sockets."""
    return [dataclasses.asdict(udp.counters) | {"local": list(udp.local_address)} for udp in link.links]


def log_arrays(link):
    """The link's log as ``link_log.npz`` arrays: ``sent_*`` (every target: ``t`` wall s since
    the link opened, ``system_id``, ``position`` (3), ``velocity``, ``acceleration``, ``yaw``) and
    ``received_*`` (every LOCAL_POSITION_NED: ``t``, ``system_id``, ``position``, ``velocity``),
    world frame."""
    with link.lock:
        sent = np.array(link.sent_log, dtype=float).reshape(-1, 12)
        received = np.array(link.received_log, dtype=float).reshape(-1, 8)
    return {"sent_t": sent[:, 0], "sent_system_id": sent[:, 1].astype(int), "sent_position": sent[:, 2:5],
            "sent_velocity": sent[:, 5:8], "sent_acceleration": sent[:, 8:11], "sent_yaw": sent[:, 11],
            "received_t": received[:, 0], "received_system_id": received[:, 1].astype(int),
            "received_position": received[:, 2:5], "received_velocity": received[:, 5:8]}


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
    grid = np.arange(start, end + 1e-9, period) if end > start else np.zeros(0)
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
