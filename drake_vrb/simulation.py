"""Run a scenario's swarm diagram and write its outputs: what ``drake-vrb simulate`` and
``drake-vrb teleop`` do, callable from Python.

Outputs in the output folder, written in this order (each atomically: a file is complete or
absent; :mod:`drake_vrb.monitoring.outputs`):

* ``summary.json`` -- ``min_obstacle_clearance`` (m, quad body to cylinder surface; null without
  obstacles), ``min_separation`` (m, centre to centre), ``collisions``, ``rms_tracking_error``
  and ``tracking_error_p999`` (m, true position against reference), ``rms_estimation_error``
  (m, estimate against truth), ``environment`` (the preset and figures flown),
  ``rotor_saturation_steps``, ``real_time_factor``, ``stop_signal``, ``error`` and more (see
  ``log.summarize``); written first, and again at the end with ``outputs`` (the files
  written) and ``write_errors``;
* with a live operator source, ``operator.yaml``: the session's operator input as an
  ``operator:`` section that replays it exactly;
* ``log.npz`` -- the log (arrays listed in :mod:`drake_vrb.monitoring.log`);
* ``obstacle_distances.png`` (the paper's Fig. 7 panel), ``min_separation.png``,
  ``tracking_error.png``, ``top_view.png``, and with the safety layer ``safety.png`` (its
  activity and the references' margins);
* ``replay.html`` -- self-contained Meshcat recording (opens offline), unless ``replay=False``
  (``plots=False``: no PNGs; studies of many runs skip both, neither changes the flight).

Outputs of an earlier run in the folder are removed before the run starts. A run that would
not fit in memory is refused before it starts (``resources.RunTooLarge``). SIGINT, SIGTERM or
SIGHUP stop the run at the next step and all of the above is still written for the simulated
time so far (``summary["interrupted"]``, ``summary["stop_signal"]``); so is a flight that
diverged or lost track of its reference (``summary["error"]``). A write error (a full disk) is
reported in ``summary["write_errors"]`` and what could be written is kept.
"""

import logging
import math
import signal
import sys
import time

import numpy as np
from pydrake.geometry import Meshcat, MeshcatParams
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus
from pydrake.systems.primitives import LogVectorOutput
from threadpoolctl import threadpool_limits

from drake_vrb.diagram import build_swarm_diagram, diagnostics, environment_summary, initialize_context
from drake_vrb.faults.report import false_alarms, fault_report, healthy_view
from drake_vrb.faults.report import log_arrays as fault_log_arrays
from drake_vrb.monitoring.interrupts import (
    EXIT_FAILED,
    EXIT_OK,
    StopOnSignals,
    interrupted_exit_code,
    signal_name,
)
from drake_vrb.monitoring.log import (
    LOGGED_PORTS,
    PLOT_FILES,
    SwarmLogger,
    finite_prefix,
    json_safe,
    plot_writers,
    summarize,
)
from drake_vrb.monitoring.outputs import RunOutputs
from drake_vrb.monitoring.resources import available_memory, check_memory, fitting_duration, gigabytes
from drake_vrb.monitoring.tracking import TrackingMonitor
from drake_vrb.monitoring.tube import TubeMonitor, tube_report
from drake_vrb.operator_input.live import LiveOperatorSource
from drake_vrb.operator_input.scripted import record_session, write_operator_yaml
from drake_vrb.quadrotor.controller import FlightFault

logger = logging.getLogger("drake_vrb")

# Every file a run may write, in the order it writes them (most valuable first).
OUTPUT_FILES = ("summary.json", "operator.yaml", "log.npz", *PLOT_FILES, "replay.html")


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
        try:
            if self.tty:
                sys.stderr.write("\r  " + line)
            else:
                sys.stderr.write("  " + line + "\n")
                self.next_report = np.floor(fraction * 10 + 1e-9) / 10 + 0.1
            sys.stderr.flush()
        except OSError:  # the terminal went away (SIGHUP): the run goes on
            self.enabled = False

    def close(self):
        if self.enabled and self.tty:
            sys.stderr.write("\n")


@threadpool_limits.wrap(limits=1, user_api="blas")
def run_simulation(scenario, out_dir, *, meshcat=None, realtime=False, duration=None,
                   operator_source=None, progress=True, chunk=0.25, replay=True, plots=True,
                   memory_limit=None, extra_outputs=None, plant_override=None):
    """Simulate ``scenario`` (a ``LoadedScenario``) and write every output into ``out_dir``;
    returns the summary dict.

    ``plant_override``: a system that replaces the controller and the plant
    (``build_swarm_diagram``), e.g. ``MavlinkSwarm`` for MAVLink vehicles.

    ``operator_source`` replaces the scenario's scripted operator (live teleoperation); a
    ``LiveOperatorSource`` is recorded into ``operator.yaml`` and its input counters go into the
    summary. ``meshcat``: a live Meshcat to draw into; without one a private headless Meshcat
    is created to record the replay (none with ``replay=False``). ``duration`` ``math.inf``:
    until a stop signal, at most as long as fits in memory. ``memory_limit``: bytes (default:
    what the machine has available). ``extra_outputs``: ``{file name: write(path, summary,
    operator_script)}``, more outputs written after ``operator.yaml`` (e.g. teleop's
    ``scenario.yaml``).

    numpy's BLAS runs single-threaded meanwhile: the swarm's matrix products are small
    (``(N, 15) x (15, 15)``), and BLAS threads waking for each of them made such a product 30x
    slower on the busy 2-core development machine (9 ms instead of 0.3 ms at N = 5000).
    """
    config = scenario.config
    duration = config.duration if duration is None else float(duration)
    if not duration > 0:
        raise ValueError(f"run_simulation duration: expected a positive number of seconds, got {duration}")
    live = meshcat is not None
    if math.isinf(duration):
        limit = memory_limit if memory_limit is not None else available_memory()
        duration = fitting_duration(scenario, limit, replay=replay) if limit is not None else duration
        if math.isfinite(duration):
            logger.info("the session ends after %.0f s at the latest: what fits in %s of memory", duration,
                        gigabytes(limit))
    check_memory(scenario, duration, replay=replay, limit=memory_limit)
    extra_outputs = dict(extra_outputs or {})
    outputs = RunOutputs(out_dir, OUTPUT_FILES + tuple(extra_outputs))
    if meshcat is None and replay:
        meshcat = headless_meshcat()

    builder = DiagramBuilder()
    swarm = builder.AddNamedSystem("swarm", build_swarm_diagram(
        scenario, meshcat=meshcat, operator_source=operator_source, plant_override=plant_override))
    safety = config.safety.enabled
    swarm_logger = builder.AddNamedSystem("logger", SwarmLogger(scenario.num_quads, config.log.period))
    mover_log = (LogVectorOutput(swarm.GetOutputPort("obstacle_motion"), builder, config.log.period)
                 if swarm.HasOutputPort("obstacle_motion") else None)
    optional = (("safety_status",) if safety else ()) + (() if scenario.ideal else ("estimated_state",))
    for name in LOGGED_PORTS + optional:
        builder.Connect(swarm.GetOutputPort(name), swarm_logger.GetInputPort(name))
    if progress:
        for note in scenario.notes:
            print(f"  note: {note}", file=sys.stderr)
    tracking = builder.AddNamedSystem("tracking", TrackingMonitor(
        scenario.num_quads, scenario.max_tracking_error, config.log.period,
        exempt=[(fault.quad, fault.time) for fault in config.faults]))
    if swarm.HasOutputPort("cooperative"):
        builder.Connect(swarm.GetOutputPort("cooperative"), tracking.get_cooperative_input_port())
    builder.Connect(swarm.GetOutputPort("state"), tracking.get_state_input_port())
    builder.Connect(swarm.GetOutputPort("flat_reference"), tracking.get_flat_reference_input_port())
    tube = builder.AddNamedSystem("tube", TubeMonitor(
        scenario.num_quads, config.controller, config.rates.controller, scenario.tube, scenario.allowances,
        exempt=[(fault.quad, fault.time) for fault in config.faults]))
    for name in ("state", "estimated_state", "flat_reference") + (
            ("cooperative",) if swarm.HasOutputPort("cooperative") else ()):
        builder.Connect(swarm.GetOutputPort(name), tube.GetInputPort(name))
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
    visualizer = swarm.GetSubsystemByName("visualizer") if meshcat is not None else None
    if visualizer is not None:
        visualizer.set_target_realtime_rate(1.0 if realtime else 0.0)
        if progress:
            sys.stderr.write(f"  {visualizer.describe()}\n")

    bar = _Progress(duration, progress)
    failure = None
    with StopOnSignals("the simulation") as stop:
        # Checked after every step: a stop signal ends AdvanceTo at the next step.
        stopped = EventStatus.ReachedTermination(diagram, "stop signal")
        simulator.set_monitor(lambda root: stopped if stop.requested else EventStatus.DidNothing())
        if visualizer is not None and replay:
            visualizer.start_recording(live=live)  # headless: record only, do not also send frames
        simulator.Initialize()
        wall_start = time.perf_counter()
        try:
            while context.get_time() < duration - 1e-12 and not stop.requested:
                simulator.AdvanceTo(min(duration, context.get_time() + chunk))
                bar.update(context.get_time())
        except FlightFault as error:
            # Stop here and still write what was logged until then; other errors propagate.
            failure = f"at t = {context.get_time():.4f} s: {error}"
        wall_time = time.perf_counter() - wall_start
        bar.close()

        limits = None
        if safety:
            constants = scenario.safety_constants()
            limits = [constants.separation, constants.margin, *constants.metric]
        log = finite_prefix(swarm_logger.arrays(swarm_logger.GetMyContextFromRoot(context), scenario.obstacles,
                                                scenario.params.radius, limits))
        log.update(scenario.world.log_arrays())
        if mover_log is not None:    # (same period and offset as the swarm log: the same samples)
            data = mover_log.FindLog(context).data().T
            log["mover_motion"] = data[:len(log["t"])].reshape(len(log["t"]), -1, 12)
        if swarm.HasOutputPort("fault_detections"):
            log.update(fault_log_arrays(config.faults, swarm.GetOutputPort("fault_detections").Eval(
                swarm.GetMyContextFromRoot(context))))
        summary = summarize(healthy_view(log), limits[2:] if safety else (1.0, 1.0, 1.0))
        if config.faults or "fault_detections" in log and (log["fault_detections"] >= 0).any():
            summary["faults"] = fault_report(log, config.faults, scenario.params.radius)
            summary["failed_quads"] = [int(i) for i in np.flatnonzero(log["fault_detections"] >= 0)]
            summary["false_alarms"] = false_alarms(log)
        summary.update({
            "scenario": str(scenario.source),
            "num_quads": int(scenario.num_quads),
            "simulated_time": float(context.get_time()),
            "wall_time": wall_time,
            "real_time_factor": float(context.get_time() / max(wall_time, 1e-9)),
            "interrupted": bool(stop.requested or failure),
            "stop_signal": signal_name(stop.signum) if stop.requested else None,
            "error": failure,
            "max_tracking_error_bound": float(scenario.max_tracking_error),
            "notes": list(scenario.notes),
            "environment": environment_summary(scenario),
            "formation_scale": scenario.formation_scale,
            "tube": tube_report(tube.get_tube_output_port().Eval(tube.GetMyContextFromRoot(context)), scenario.tube,
                                scenario.allowances),
            **diagnostics(swarm, context),
        })
        script = None
        if recording is not None:
            script = recording.script(context)
            script.keyframes = list(config.operator.keyframes)  # a keyframed VRB keeps its keyframes
            source_context = operator_source.GetMyContextFromRoot(context)
            summary.update({
                "operator_yaml": str(outputs.path("operator.yaml")),
                "input_rejected": operator_source.rejected_count(source_context),
                "input_messages": operator_source.messages_received(source_context),
                "operator_input": operator_source.input_report(source_context),
                "formation_requests_sent": len(script.formation_requests),
            })
        write_outputs(outputs, summary, log, scenario, script=script,
                      visualizer=visualizer if replay else None, extra_outputs=extra_outputs, plots=plots)
        if stop.requested and summary["stop_signal"] is None:  # a signal while writing
            summary["stop_signal"] = signal_name(stop.signum)
    return summary


def exit_code(summary):
    """The command line's exit code for a run's summary (``interrupts``): 1 if it failed or an
    output could not be written, 128 + the signal number if a signal stopped it, else 0."""
    if summary.get("error") or summary.get("write_errors"):
        return EXIT_FAILED
    if summary.get("stop_signal"):
        return interrupted_exit_code(getattr(signal, summary["stop_signal"]))
    return EXIT_OK


def write_outputs(outputs, summary, log, scenario, script=None, visualizer=None, extra_outputs=None,
                  plots=True):
    """Write a run's outputs into ``outputs`` (a ``RunOutputs``) in order of value: the
    summary, the operator script, ``extra_outputs`` (as in :func:`run_simulation`), the log,
    the plots (unless ``plots`` is false), the replay of ``visualizer``, and the summary again
    with ``outputs`` (what was written) and ``write_errors``. Updates ``summary``."""
    summary.update(outputs=[], write_errors={}, outputs_complete=False)
    outputs.write_json("summary.json", json_safe(summary))
    if script is not None:
        outputs.write("operator.yaml", lambda path: write_operator_yaml(script, path))
    for name, write in (extra_outputs or {}).items():
        outputs.write(name, lambda path, write=write: write(path, summary, script))
    outputs.write("log.npz", lambda path: np.savez_compressed(path, **log))
    if plots:
        writers = plot_writers(log, safety_diameter=scenario.library.safety_diameter,
                               edges=[scenario.library[name].edges for name in scenario.library.names])
        for name, draw in writers.items():
            outputs.write(name, draw)
    if visualizer is not None:
        outputs.write("replay.html", visualizer.finish_recording)
        summary["replay"] = visualizer.replay_stats
    summary.update(outputs=list(outputs.written), write_errors=dict(outputs.errors),
                   outputs_complete=not outputs.errors)
    outputs.write_json("summary.json", json_safe(summary))
    summary["outputs"], summary["write_errors"] = list(outputs.written), dict(outputs.errors)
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


