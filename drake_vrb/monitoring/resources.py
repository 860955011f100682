"""How much memory a run will take, estimated before it starts, and what to change when it
does not fit.

A run keeps, for its whole duration: the log (Drake ``VectorLog``s of the logged ports, one
sample every ``log.period``; each preallocates ``DRAKE_LOG_CAPACITY`` samples twice, for the
system and for its context, and grows by half when full), the Meshcat recording of the replay
(one transform per quad, per formation edge and for the VRB, every ``visualization.period``)
and, at the end, the arrays, figures and HTML page made from them. The planner's assignment
needs an ``N x N`` cost matrix. :func:`estimate_memory` adds these from the scenario's settings
(the constants were measured on runs of 5 to 2000 quads, benchmarks/bench_memory.py; the
estimate errs on the high side); :func:`check_memory` refuses a run that would not fit and says
how to make it fit.

The estimate reads the scenario's settings in one place (:func:`estimate_memory`): a new
setting that changes what a run keeps (log decimation, a lighter replay) belongs there.
"""

import dataclasses
import math
import os

from drake_vrb.math.layouts import FLAT_OUTPUTS, JET_SIZE, STATE_SIZE, VRB_JET_SIZE

# Measured with benchmarks/bench_memory.py (peak resident set of drake-vrb simulate, N = 5 to
# 2000, 10 to 40 s, with and without the replay and edges): the estimate is 1.05 to 1.35 times
# the measured peak.
BASE_BYTES = 280e6  # Python, pydrake, scipy, matplotlib and the diagram of a small swarm
DRAKE_LOG_CAPACITY = 1000  # samples a Drake VectorLog allocates up front (system and context)
LOG_GROWTH = 1.5  # a VectorLog's capacity when it grows, relative to its samples
REPLAY_BYTES_PER_OBJECT_FRAME = 1250.0  # measured 1000-1150: recording, StaticHtml page, its copy
PER_QUAD_BYTES = 40e3  # the systems' per-quad arrays, the figures, a Drake QuadrotorPlant
ANALYSIS_COPIES = 1.0  # the log's arrays (log.npz), made from the Drake logs at the end


def log_width(num_quads):
    """Numbers per log sample: ``state`` 12 N, ``flat_reference`` 20 N, ``vrb_jet`` 30,
    ``formation_index`` 1 and ``slot_assignment`` N (``log.LOGGED_PORTS``)."""
    return (STATE_SIZE + JET_SIZE * FLAT_OUTPUTS + 1) * num_quads + VRB_JET_SIZE + 1


@dataclasses.dataclass(frozen=True)
class MemoryEstimate:
    """Bytes a run needs, by part (``log``, ``replay``, ``planner``, ``swarm``, ``base``)."""

    parts: dict

    @property
    def total(self):
        return float(sum(self.parts.values()))

    def describe(self):
        return ", ".join(f"{name} {gigabytes(value)}" for name, value in self.parts.items() if value >= 1e6)


def gigabytes(num_bytes):
    return f"{num_bytes / 1e9:.2f} GB" if num_bytes >= 1e8 else f"{num_bytes / 1e6:.0f} MB"


def estimate_memory(scenario, duration, *, replay=True):
    """:class:`MemoryEstimate` of flying ``scenario`` (a ``LoadedScenario``) for ``duration``
    s, recording the replay if ``replay`` (or a live Meshcat)."""
    config = scenario.config
    n = scenario.num_quads
    samples = math.floor(duration / config.log.period) + 1
    width = log_width(n)
    drake_log = 8.0 * width * (DRAKE_LOG_CAPACITY + max(DRAKE_LOG_CAPACITY, LOG_GROWTH * samples))
    analysis = ANALYSIS_COPIES * 8.0 * samples * (width + n * len(scenario.obstacles))
    parts = {"log": drake_log + analysis}
    if replay:
        frames = math.floor(duration / config.visualization.period) + 1
        edges = max((len(f.edges) for f in scenario.library), default=0) if config.visualization.edges else 0
        trails = n * 3 * 8.0 / 0.125 * duration if config.visualization.trails else 0.0
        parts["replay"] = frames * (n + edges + 1) * REPLAY_BYTES_PER_OBJECT_FRAME + trails
    parts["planner"] = 16.0 * n * n  # the assignment's cost matrix and scipy's copy
    parts["swarm"] = PER_QUAD_BYTES * n
    parts["base"] = BASE_BYTES
    return MemoryEstimate(parts)


def available_memory():
    """Bytes this process may still use: the kernel's MemAvailable (plus what this process
    already holds), capped by a cgroup memory limit; None if unknown (not Linux)."""
    try:
        with open("/proc/meminfo") as f:
            info = {line.split(":")[0]: float(line.split()[1]) * 1024 for line in f if ":" in line}
        available = info["MemAvailable"]
        with open("/proc/self/statm") as f:
            available += float(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, KeyError, ValueError, IndexError):
        return None
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            with open(path) as f:
                text = f.read().strip()
        except OSError:
            continue
        if text.isdigit():
            available = min(available, float(text))
    return available


class RunTooLarge(ValueError):
    """The run would need more memory than allowed; the message says how to make it fit."""


def _decimated(scenario, log=1, visualization=1):
    """``scenario`` with its log and visualization periods multiplied."""
    config = scenario.config
    config = dataclasses.replace(
        config, log=dataclasses.replace(config.log, period=config.log.period * log),
        visualization=dataclasses.replace(config.visualization, period=config.visualization.period * visualization))
    return dataclasses.replace(scenario, config=config)


def fitting_duration(scenario, limit, *, replay=True):
    """The longest duration (s) whose estimate stays within ``limit`` bytes (0 if none)."""
    if estimate_memory(scenario, 0.0, replay=replay).total > limit:
        return 0.0
    low, high = 0.0, 1.0
    while estimate_memory(scenario, high, replay=replay).total <= limit and high < 1e9:
        low, high = high, 2.0 * high
    for _ in range(50):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if estimate_memory(scenario, middle, replay=replay).total <= limit else (low, middle)
    return low


def check_memory(scenario, duration, *, replay=True, limit=None):
    """The :class:`MemoryEstimate` of the run; RunTooLarge if it exceeds ``limit`` bytes
    (default :func:`available_memory`), with what would make it fit: a longer ``log.period``
    (log decimation) or ``visualization.period`` (fewer replay frames), no replay, a shorter
    duration."""
    estimate = estimate_memory(scenario, duration, replay=replay)
    limit = available_memory() if limit is None else float(limit)
    if limit is None or estimate.total <= limit:
        return estimate
    advice = []
    log_period, frame_period = scenario.config.log.period, scenario.config.visualization.period
    # Decimate the log, the replay's frames, or (if neither alone fits) both, by powers of 2
    # (the periods stay whole multiples of the rates).
    for log, frames in [(True, False)] + ([(False, True), (True, True)] if replay else []):
        if log and frames and advice:
            continue
        for factor in (2 ** k for k in range(1, 21)):
            if estimate_memory(_decimated(scenario, factor if log else 1, factor if frames else 1), duration,
                               replay=replay).total <= limit:
                periods = ([f"log.period: {log_period * factor:g}"] if log else []) + \
                          ([f"visualization.period: {frame_period * factor:g}"] if frames else [])
                advice.append(" and ".join(periods) + f" ({factor}x fewer samples)")
                break
    if replay and estimate_memory(scenario, duration, replay=False).total <= limit:
        advice.append("no replay (--no-replay)")
    longest = fitting_duration(scenario, limit, replay=replay)
    if longest > 0:  # rounded down to 3 digits, so that the advice fits
        step = 10.0 ** (math.floor(math.log10(longest)) - 2)
        advice.append(f"--duration {math.floor(longest / step) * step:.3g} or less")
    fixed = estimate_memory(scenario, 0.0, replay=False)
    fix = ("; to fit, use any of: " + "; ".join(advice)) if advice else \
        (f"; even the shortest run without a replay needs {gigabytes(fixed.total)} ({fixed.describe()}; Drake's "
         f"logs allocate {DRAKE_LOG_CAPACITY} samples up front, the planner an N x N assignment): fly fewer quads")
    raise RunTooLarge(
        f"this run needs about {gigabytes(estimate.total)} of memory ({estimate.describe()}) for "
        f"{scenario.num_quads} quads over {duration:g} s, more than the {gigabytes(limit)} available{fix}")
