"""What a run's faults did, from its log alone: when each was detected, and how close the healthy
quads came to the failed ones.

A failed quad is no longer part of the swarm: from its fault's time on, the run's headline
figures (collisions, separation, clearances, tracking) are those of the healthy quads
(:func:`healthy_view`), and :func:`fault_report` gives each fault's own: its detection time and
latency, the least body-to-body distance of any healthy quad to it and the contacts among them,
and whether (and when) the failed quad reached the ground.
"""

import numpy as np

from drake_vrb.faults.config import KINDS

FAR = 1.0e7   # m: where a failed quad is put in the healthy view (10 m apart from each other)


def log_arrays(faults, detections):
    """The ``log.npz`` arrays of the faults: ``fault_quads`` (F,), ``fault_times`` (F,) s,
    ``fault_kinds`` (F,) indices into ``faults.config.KINDS``, ``fault_detections`` (N,) s
    (each quad's detection time, -1 if never found failed)."""
    return {"fault_quads": np.array([f.quad for f in faults], np.int64),
            "fault_times": np.array([f.time for f in faults], float),
            "fault_kinds": np.array([KINDS.index(f.kind) for f in faults], np.int64),
            "fault_detections": np.asarray(detections, float)}


def failed_mask(log):
    """``(T, N)`` True where a quad has failed: from its scheduled fault's time, or from its
    detection if that came first. A quad found failed with no fault scheduled (a false alarm,
    :func:`false_alarms`) is healthy: it stays in the swarm's figures."""
    t, n = log["t"], log["positions"].shape[1]
    since = np.full(n, np.inf)
    for quad, time in zip(log.get("fault_quads", ()), log.get("fault_times", ())):
        since[quad] = min(since[quad], time)
    detections = np.asarray(log.get("fault_detections", np.full(n, -1.0)), float)
    found = (detections >= 0) & np.isfinite(since)
    since[found] = np.minimum(since[found], detections[found])
    return t[:, None] >= since[None, :]


def false_alarms(log):
    """``{"quad", "detected"}`` (s) of each quad found failed with no fault scheduled: it was
    healthy, and from then on the safety layer braked its reference to a stop and kept the
    others off it."""
    detections = np.asarray(log.get("fault_detections", ()), float)
    scheduled = set(int(q) for q in log.get("fault_quads", ()))
    return [{"quad": int(q), "detected": float(detections[q])} for q in np.flatnonzero(detections >= 0)
            if int(q) not in scheduled]


def healthy_view(log):
    """The log with every failed quad, from its failure on, moved far away (each 10 m from the
    others) so that the summary's figures are the healthy swarm's; the log itself is unchanged."""
    mask = failed_mask(log)
    if not mask.any():
        return log
    view = dict(log)
    for key in ("positions", "reference_positions", "estimated_positions"):
        if key not in log:
            continue
        moved = np.array(log[key], float)
        rows, quads = np.nonzero(mask)
        moved[rows, quads] = np.stack([FAR + 10.0 * quads, np.zeros(len(quads)), np.full(len(quads), FAR)], 1)
        view[key] = moved
    return view


def fault_report(log, faults, quad_radius):
    """One entry per fault: ``quad``, ``kind``, ``time``, ``detected`` (s or None),
    ``detection_latency`` (s or None), ``min_distance_to_healthy`` (m, body to body, after the
    fault), ``contacts_with_healthy`` ((sample, healthy quad) pairs touching it) and
    ``ground_impact`` (s or None: the first sample with its body below z = 0)."""
    t, positions = log["t"], np.asarray(log["positions"], float)
    mask = failed_mask(log)
    detections = np.asarray(log.get("fault_detections", np.full(positions.shape[1], -1.0)), float)
    out = []
    for fault in faults:
        after = t >= fault.time
        entry = {"quad": fault.quad, "kind": fault.kind, "time": fault.time, "detected": None,
                 "detection_latency": None, "min_distance_to_healthy": None, "contacts_with_healthy": 0,
                 "ground_impact": None}
        if detections[fault.quad] >= 0:
            entry["detected"] = float(detections[fault.quad])
            entry["detection_latency"] = float(detections[fault.quad] - fault.time)
        if after.any():
            own = positions[after, fault.quad]
            healthy = ~mask[after]
            gaps = np.linalg.norm(positions[after] - own[:, None], axis=-1) - 2.0 * quad_radius
            gaps = np.where(healthy, gaps, np.inf)
            finite = np.all(np.isfinite(own), axis=1)
            if finite.any():
                entry["min_distance_to_healthy"] = float(gaps[finite].min())
                entry["contacts_with_healthy"] = int(np.count_nonzero(gaps[finite] < 0))
            below = np.flatnonzero(finite & (own[:, 2] - quad_radius < 0))
            if below.size:
                entry["ground_impact"] = float(t[after][below[0]])
        out.append(entry)
    return out
