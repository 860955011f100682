"""``drake-vrb simulate``: run a scenario, then write the replay, the log, the summary and plots.

Outputs in ``--out DIR``:

* ``replay.html`` -- self-contained Meshcat recording (opens offline);
* ``log.npz`` -- ``t`` (T,), ``positions`` (T, N, 3) actual and ``reference_positions``
  (T, N, 3) world [m], ``yaw`` (T, N), ``vrb_position`` (T, 3), ``vrb_euler`` (T, 3),
  ``vrb_yaw`` (T,), ``formation_index`` (T,), ``slot_assignment`` (T, N) (slot of each quad
  in that formation), ``obstacles`` (K, 3) rows [x, y, radius],
  ``quad_radius`` [m];
* ``summary.json`` -- ``min_obstacle_clearance`` (m, quad body to cylinder surface; null without
  obstacles),
  ``min_separation`` (m, centre to centre), ``collisions``, ``rms_tracking_error`` (m),
  ``rotor_saturation_steps``, ``real_time_factor`` and more (see ``summarize``);
* ``obstacle_distances.png`` (the paper's Fig. 7 panel), ``min_separation.png``,
  ``tracking_error.png``, ``top_view.png``.

A run interrupted with Ctrl-C stops at the current step and still writes all of the above for
the simulated time so far (``summary["interrupted"]`` is true).
"""

import json
import pathlib
import sys
import time

import numpy as np

DEFAULT_SCENARIO = "diagrams/paper_200_msl.yaml"  # resolved by scenario.shipped_file
LOG_PERIOD = 1.0 / 32.0  # s; log and replay rate (an exact binary fraction).


def add_arguments(parser):
    parser.add_argument("scenario", nargs="?", default=None,
                        help=f"scenario YAML (default: {DEFAULT_SCENARIO}, the paper's 200-quad run)")
    parser.add_argument("--duration", type=float, default=None, help="simulated seconds (default: the scenario's)")
    parser.add_argument("--out", default=None, help="output directory (default: out/<scenario name>)")
    parser.add_argument("--meshcat", action="store_true", help="also show the run live in Meshcat (prints the URL)")
    parser.add_argument("--realtime", action="store_true", help="run at real-time rate")
    parser.add_argument("--plant", choices=["swarm_rk4", "swarm", "drake"], default=None,
                        help="override the scenario's plant: the vectorized plant (RK4 fast path or "
                             "continuous) or N Drake QuadrotorPlants")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args):
    from drake_vrb.scenario import ScenarioError, load_scenario, shipped_file

    path = pathlib.Path(args.scenario) if args.scenario else shipped_file(DEFAULT_SCENARIO)
    try:
        scenario = load_scenario(path)
    except ScenarioError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    if args.duration is not None and not args.duration > 0:
        print(f"error: --duration: expected a positive number of seconds, got {args.duration}", file=sys.stderr)
        return 2
    if args.plant:
        scenario.plant = args.plant
    out_dir = pathlib.Path(args.out) if args.out else pathlib.Path("out") / path.stem
    meshcat = None
    if args.meshcat:
        from pydrake.geometry import StartMeshcat
        meshcat = StartMeshcat()
    summary = run_simulation(scenario, out_dir, meshcat=meshcat, realtime=args.realtime,
                             duration=args.duration, progress=not args.no_progress)
    print_summary(summary, out_dir)
    if meshcat is not None and sys.stdin.isatty():
        input("Meshcat is still serving the last frame; press Enter to quit.")
    if summary["error"]:
        print(f"error: the simulation stopped early: {summary['error']}", file=sys.stderr)
        return 1
    return 0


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
    """Simulate ``scenario`` and write every output into ``out_dir``; returns the summary dict.

    ``operator_source`` replaces the scenario's scripted operator (live teleoperation).
    ``meshcat``: a live Meshcat to draw into; without one a private headless Meshcat is
    created so that the replay can be recorded.
    """
    from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput

    from drake_vrb.diagram import build_swarm_diagram, diagnostics, initialize_context
    from drake_vrb.monitors import FlightDiverged

    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    duration = scenario.duration if duration is None else float(duration)
    if not duration > 0:
        raise ValueError(f"run_simulation duration: expected a positive number of seconds, got {duration}")
    live = meshcat is not None
    if meshcat is None:
        meshcat = _headless_meshcat()

    builder = DiagramBuilder()
    swarm = builder.AddNamedSystem("swarm", build_swarm_diagram(
        scenario, meshcat=meshcat, operator_source=operator_source))
    loggers = {name: LogVectorOutput(swarm.GetOutputPort(name), builder, LOG_PERIOD)
               for name in ("state", "flat_reference", "vrb_jet", "formation_index", "slot_assignment")}
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    initialize_context(swarm, context, scenario)
    simulator.set_target_realtime_rate(1.0 if realtime else 0.0)
    if diagram.num_continuous_states():
        ResetIntegratorFromFlags(simulator, "runge_kutta3", scenario.rates.controller)
        simulator.get_mutable_integrator().set_fixed_step_mode(True)
    visualizer = swarm.GetSubsystemByName("visualizer")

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

    log = _finite_prefix(_collect_log(scenario, swarm, loggers, context))
    np.savez_compressed(out_dir / "log.npz", **log)
    visualizer.finish_recording(out_dir / "replay.html")
    summary = summarize(log)
    summary.update({
        "scenario": str(getattr(scenario, "source", "")),
        "num_quads": int(scenario.num_quads),
        "simulated_time": float(context.get_time()),
        "wall_time": wall_time,
        "real_time_factor": float(context.get_time() / max(wall_time, 1e-9)),
        "interrupted": interrupted,
        "error": failure,
        **diagnostics(swarm, context),
    })
    (out_dir / "summary.json").write_text(json.dumps(_json_safe(summary), indent=2, allow_nan=False) + "\n")
    write_plots(log, out_dir, safety_diameter=scenario.library.safety_diameter,
                edges=[scenario.library[name].edges for name in scenario.library.names])
    return summary


def _json_safe(value):
    """Strict JSON has no Infinity or NaN: such numbers (e.g. the clearance of a run without
    obstacles) are written as null."""
    if isinstance(value, dict):
        return {key: _json_safe(entry) for key, entry in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(entry) for entry in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def _finite_prefix(log):
    """The log up to (not including) the first sample where any quad's state is not finite."""
    bad = ~np.all(np.isfinite(log["positions"]), axis=(1, 2))
    if not bad.any():
        return log
    end = int(np.argmax(bad))
    return {key: value if key in ("obstacles", "quad_radius") else value[:end]
            for key, value in log.items()}


def _headless_meshcat():
    """A private Meshcat that only records the replay (nobody is meant to connect to it, so
    its "listening at http://..." message is not printed)."""
    import logging

    from pydrake.geometry import Meshcat, MeshcatParams
    params = MeshcatParams()
    params.port = 0  # any free port: runs (and tests) can go in parallel.
    drake_logger = logging.getLogger("drake")
    level = drake_logger.level
    drake_logger.setLevel(logging.WARNING)
    try:
        return Meshcat(params)
    finally:
        drake_logger.setLevel(level)


def _collect_log(scenario, swarm, loggers, root_context):
    n = scenario.num_quads
    logs = {name: logger.FindLog(root_context) for name, logger in loggers.items()}
    t = logs["state"].sample_times()
    state = logs["state"].data().T.reshape(len(t), n, 12)
    flat = logs["flat_reference"].data().T.reshape(len(t), n, 5, 4)
    vrb = logs["vrb_jet"].data().T.reshape(len(t), 2, 5, 3)
    from drake_vrb.diagram import scenario_obstacles
    return {
        "t": t,
        "positions": state[:, :, :3],
        "euler": state[:, :, 3:6],
        "yaw": state[:, :, 5],
        "reference_positions": flat[:, :, 0, :3],
        "reference_yaw": flat[:, :, 0, 3],
        "vrb_position": vrb[:, 0, 0],
        "vrb_velocity": vrb[:, 0, 1],
        "vrb_euler": vrb[:, 1, 0],
        "vrb_yaw": vrb[:, 1, 0, 2],
        "formation_index": logs["formation_index"].data()[0],
        "slot_assignment": logs["slot_assignment"].data().T.round().astype(int),
        "obstacles": scenario_obstacles(scenario),
        "quad_radius": np.float64(scenario.quadrotor.params().radius),
    }


def summarize(log):
    """Summary figures of a run, computed from the arrays of ``log.npz`` only (so that anyone
    can recompute them from the file)."""
    from drake_vrb.monitors import clearance_metrics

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


def write_plots(log, out_dir, safety_diameter=None, edges=None):
    """The four PNGs of a run; ``edges[k]`` are the neighbour edges of formation k."""
    from drake_vrb import plots
    from drake_vrb.monitors import clearance_metrics

    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t, positions, quad_radius = log["t"], log["positions"], float(log["quad_radius"])
    if len(t) == 0:
        return
    metrics = clearance_metrics(t, positions, log["obstacles"], quad_radius)
    plots.plot_obstacle_distances(t, positions, log["obstacles"], quad_radius, out_dir / "obstacle_distances.png")
    plots.plot_min_separation(t, metrics["separation_series"], quad_radius, out_dir / "min_separation.png",
                              safety_diameter=safety_diameter)
    plots.plot_tracking_error(t, positions, log["reference_positions"], out_dir / "tracking_error.png")
    edges_at = None
    if edges is not None:
        from drake_vrb.visualization import quad_edges

        def edges_at(k):
            return quad_edges(edges[int(round(log["formation_index"][k]))], log["slot_assignment"][k])
    plots.plot_top_view_montage(t, positions, log["obstacles"], quad_radius, out_dir / "top_view.png",
                                vrb_position=log["vrb_position"], edges_at=edges_at)


def print_summary(summary, out_dir):
    print(f"simulated {summary['simulated_time']:.2f} s of {summary['num_quads']} quads in "
          f"{summary['wall_time']:.1f} s ({summary['real_time_factor']:.1f}x real time)"
          + (" -- interrupted" if summary["interrupted"] else ""))
    print(f"  min obstacle clearance {summary['min_obstacle_clearance']:.3f} m, min separation "
          f"{summary['min_separation']:.3f} m, collisions {summary['collisions']}, RMS tracking error "
          f"{summary['rms_tracking_error'] * 100:.2f} cm, rotor saturation steps {summary['rotor_saturation_steps']}")
    for name in ("replay.html", "log.npz", "summary.json", "obstacle_distances.png",
                 "min_separation.png", "tracking_error.png", "top_view.png"):
        print(f"  wrote {pathlib.Path(out_dir) / name}")
