"""Run a scenario's swarm diagram and write its outputs: what ``drake-vrb simulate`` and
``drake-vrb teleop`` do, callable from Python.

Outputs in the output folder:

* ``replay.html`` -- self-contained Meshcat recording (opens offline);
* ``log.npz`` -- the log (arrays listed in :mod:`drake_vrb.monitoring.log`);
* ``summary.json`` -- ``min_obstacle_clearance`` (m, quad body to cylinder surface; null without
  obstacles), ``min_separation`` (m, centre to centre), ``collisions``, ``rms_tracking_error``
  (m), ``rotor_saturation_steps``, ``real_time_factor`` and more (see ``log.summarize``);
* ``obstacle_distances.png`` (the paper's Fig. 7 panel), ``min_separation.png``,
  ``tracking_error.png``, ``top_view.png``;
* with a live operator source, ``operator.yaml``: the session's operator input as an
  ``operator:`` section that replays it exactly.

A run interrupted with Ctrl-C stops at the current step and still writes all of the above for
the simulated time so far (``summary["interrupted"]`` is true).
"""

import json
import logging
import pathlib
import sys
import time

import numpy as np
from pydrake.geometry import Meshcat, MeshcatParams
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from drake_vrb.diagram import build_swarm_diagram, diagnostics, initialize_context
from drake_vrb.monitoring.clearance import FlightDiverged
from drake_vrb.monitoring.log import (
    LOGGED_PORTS,
    finite_prefix,
    json_safe,
    log_arrays,
    summarize,
    write_plots,
)
from drake_vrb.operator_input.live import LiveOperatorSource
from drake_vrb.operator_input.scripted import record_session, write_operator_yaml

OUTPUT_FILES = ("replay.html", "log.npz", "summary.json", "obstacle_distances.png",
                "min_separation.png", "tracking_error.png", "top_view.png")


class _Progress:
    """Progress on stderr: a live bar on a terminal, a line every 10 % otherwise."""

    def __init__(self, total, enabled):
        self.total, self.enabled, self.start = total, enabled and total > 0, time.perf_counter()
        self.tty = sys.stderr.isatty()
        self.next_report = 0.1

    def update(self, t):
        if not self.enabled:
            return
        fraction = min(t / self.total, 1.0)
        if not self.tty and fraction < self.next_report - 1e-9:
            return
        wall = time.perf_counter() - self.start
        line = (f"[{'#' * int(30 * fraction):<30}] {t:7.2f}/{self.total:.2f} s sim, "
                f"{wall:6.1f} s wall, {t / max(wall, 1e-9):5.1f}x real time")
        if self.tty:
            sys.stderr.write("\r  " + line)
        else:
            sys.stderr.write("  " + line + "\n")
            self.next_report = np.floor(fraction * 10 + 1e-9) / 10 + 0.1
        sys.stderr.flush()

    def close(self):
        if self.enabled and self.tty:
            sys.stderr.write("\n")


def run_simulation(scenario, out_dir, *, meshcat=None, realtime=False, duration=None,
                   operator_source=None, progress=True, chunk=0.25):
    """Simulate ``scenario`` (a ``LoadedScenario``) and write every output into ``out_dir``;
    returns the summary dict.

    ``operator_source`` replaces the scenario's scripted operator (live teleoperation); a
    ``LiveOperatorSource`` is recorded into ``operator.yaml`` and its input counters go into the
    summary. ``meshcat``: a live Meshcat to draw into; without one a private headless Meshcat
    is created so that the replay can be recorded.
    """
    config = scenario.config
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    duration = config.duration if duration is None else float(duration)
    if not duration > 0:
        raise ValueError(f"run_simulation duration: expected a positive number of seconds, got {duration}")
    live = meshcat is not None
    if meshcat is None:
        meshcat = headless_meshcat()

    builder = DiagramBuilder()
    swarm = builder.AddNamedSystem("swarm", build_swarm_diagram(
        scenario, meshcat=meshcat, operator_source=operator_source))
    loggers = {name: LogVectorOutput(swarm.GetOutputPort(name), builder, config.log.period)
               for name in LOGGED_PORTS}
    recording = None
    if isinstance(operator_source, LiveOperatorSource):
        recording = record_session(
            builder, operator_source, scenario.library.names, operator_source.formation_buttons,
            ports=(swarm.GetOutputPort("operator_command"), swarm.GetOutputPort("formation_request")))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator_config(realtime), simulator)
    context = simulator.get_mutable_context()
    initialize_context(swarm, context, scenario)
    visualizer = swarm.GetSubsystemByName("visualizer")
    visualizer.set_target_realtime_rate(1.0 if realtime else 0.0)
    if progress:
        sys.stderr.write(f"  {visualizer.describe()}\n")

    bar = _Progress(duration, progress)
    interrupted, failure = False, None
    visualizer.start_recording(live=live)  # headless: record only, do not also send frames
    simulator.Initialize()
    wall_start = time.perf_counter()
    try:
        while context.get_time() < duration - 1e-12:
            simulator.AdvanceTo(min(duration, context.get_time() + chunk))
            bar.update(context.get_time())
    except KeyboardInterrupt:
        interrupted = True
    except FlightDiverged as error:
        # Stop here and still write what was logged until then; other errors propagate.
        interrupted, failure = True, f"at t = {context.get_time():.4f} s: {error}"
    wall_time = time.perf_counter() - wall_start
    bar.close()

    logs = {name: logger.FindLog(context) for name, logger in loggers.items()}
    log = finite_prefix(log_arrays(logs, scenario.obstacles, scenario.params.radius))
    np.savez_compressed(out_dir / "log.npz", **log)
    visualizer.finish_recording(out_dir / "replay.html")
    summary = summarize(log)
    summary.update({
        "scenario": str(scenario.source),
        "num_quads": int(scenario.num_quads),
        "simulated_time": float(context.get_time()),
        "wall_time": wall_time,
        "real_time_factor": float(context.get_time() / max(wall_time, 1e-9)),
        "interrupted": interrupted,
        "error": failure,
        **diagnostics(swarm, context),
        "replay": visualizer.replay_stats,
    })
    if recording is not None:
        script = recording.script(context)
        script.keyframes = list(config.operator.keyframes)  # a keyframed VRB keeps its keyframes
        write_operator_yaml(script, out_dir / "operator.yaml")
        source_context = operator_source.GetMyContextFromRoot(context)
        summary.update({
            "operator_yaml": str(out_dir / "operator.yaml"),
            "input_rejected": operator_source.rejected_count(source_context),
            "input_messages": operator_source.messages_received(source_context),
            "formation_requests_sent": len(script.formation_requests),
        })
    (out_dir / "summary.json").write_text(json.dumps(json_safe(summary), indent=2, allow_nan=False) + "\n")
    write_plots(log, out_dir, safety_diameter=scenario.library.safety_diameter,
                edges=[scenario.library[name].edges for name in scenario.library.names])
    return summary


def headless_meshcat():
    """A private Meshcat that only records the replay (nobody is meant to connect to it, so
    its "listening at http://..." message is not printed)."""
    params = MeshcatParams()
    params.host = "127.0.0.1"  # loopback only
    params.port = 0  # any free port: runs (and tests) can go in parallel.
    drake_logger = logging.getLogger("drake")
    level = drake_logger.level
    drake_logger.setLevel(logging.WARNING)
    try:
        return Meshcat(params)
    finally:
        drake_logger.setLevel(level)


