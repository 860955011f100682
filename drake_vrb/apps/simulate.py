"""``drake-vrb simulate``: run a scenario, then write the summary, the log, plots and the replay
(:mod:`drake_vrb.simulation`). Exit codes: 0 success, 1 a failed run (diverged, lost track, an
output not written), 2 bad input, 128 + signal number when interrupted (outputs kept)."""

import dataclasses
import math
import pathlib
import sys

from drake_vrb.apps.arguments import add_run_arguments, named_file, open_meshcat
from drake_vrb.environment.config import EnvironmentConfig
from drake_vrb.environment.presets import PRESETS
from drake_vrb.math.bounded_yaml import InputFileError
from drake_vrb.monitoring.interrupts import EXIT_BAD_INPUT
from drake_vrb.monitoring.outputs import OutputDirError
from drake_vrb.monitoring.resources import RunTooLarge
from drake_vrb.monitoring.tube import describe_report
from drake_vrb.scenario import PLANTS, ScenarioError, load_scenario, resolve_scenario, shipped_file
from drake_vrb.simulation import exit_code, run_simulation

DEFAULT_SCENARIO = "diagrams/paper_200_msl.yaml"  # resolved by scenario.shipped_file


def add_arguments(parser):
    parser.add_argument("scenario", nargs="?", default=None,
                        help=f"scenario YAML (default: {DEFAULT_SCENARIO}, the paper's 200-quad run)")
    add_run_arguments(parser, "simulated seconds (default: the scenario's)")
    parser.add_argument("--meshcat", action="store_true", help="also show the run live in Meshcat (prints the URL)")
    parser.add_argument("--realtime", action="store_true", help="run at real-time rate")
    parser.add_argument("--plant", choices=PLANTS, default=None,
                        help="override the scenario's plant: the vectorized plant (RK4 fast path or "
                             "continuous) or N Drake QuadrotorPlants")
    parser.add_argument("--environment", choices=PRESETS, default=None,
                        help="fly in this environment preset instead of the scenario's environment key "
                             "(wind, aerodynamics, motors, model error, sensing, downwash; docs/scenarios.md)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def error(message):
    print(f"error: {message}", file=sys.stderr)
    return EXIT_BAD_INPUT


def run(args):
    try:
        path = named_file(args.scenario) if args.scenario else shipped_file(DEFAULT_SCENARIO)
        scenario = load_scenario(path)
        changes = {"plant": args.plant} if args.plant else {}
        if args.environment:
            changes["environment"] = EnvironmentConfig(preset=args.environment, seed=scenario.config.environment.seed)
        if changes:  # validated again: e.g. Drake's plant has its own gravity
            scenario = resolve_scenario(dataclasses.replace(scenario.config, **changes), scenario.source,
                                        scenario.base_dir)
    except (ScenarioError, InputFileError) as problem:
        return error(problem)
    out_dir = args.out or pathlib.Path("out") / path.stem
    if args.listen and not args.meshcat:
        print("note: --listen has no effect without --meshcat (a headless run listens nowhere)", file=sys.stderr)
    meshcat = open_meshcat(args.listen) if args.meshcat else None
    try:
        summary = run_simulation(scenario, out_dir, meshcat=meshcat, realtime=args.realtime,
                                 duration=args.duration, progress=not args.no_progress,
                                 replay=not args.no_replay, memory_limit=args.max_memory)
    except (RunTooLarge, OutputDirError) as problem:
        return error(problem)
    print_summary(summary, out_dir)
    if meshcat is not None and sys.stdin.isatty() and not summary["stop_signal"]:
        try:
            input("Meshcat is still serving the last frame; press Enter to quit.")
        except (EOFError, KeyboardInterrupt):
            pass
    return exit_code(summary)


def print_summary(summary, out_dir):
    """What a run did and wrote, on stdout; its failure, interruption and write errors on
    stderr."""
    print(f"simulated {summary['simulated_time']:.2f} s of {summary['num_quads']} quads in "
          f"{summary['wall_time']:.1f} s ({summary['real_time_factor']:.1f}x real time)"
          + (f" -- stopped by {summary['stop_signal']}" if summary["stop_signal"] else ""))
    print(f"  min obstacle clearance {_metres(summary['min_obstacle_clearance'])}, min separation "
          f"{_metres(summary['min_separation'])}, collisions {summary['collisions']}, tracking error "
          f"{summary['rms_tracking_error'] * 100:.2f} cm RMS ({summary['tracking_error_p999'] * 100:.2f} cm at "
          f"99.9 %), rotor saturation steps {summary['rotor_saturation_steps']}")
    environment = summary.get("environment", {})
    if not environment.get("ideal", True):
        print(f"  environment {environment['preset']} (seed {environment['seed']}): estimate "
              f"{summary['rms_estimation_error'] * 100:.2f} cm RMS off the true positions")
    if summary.get("tube"):
        line, warning = describe_report(summary["tube"])
        print(f"  {line}")
        if warning:
            print(warning, file=sys.stderr)
    alarms = summary.get("false_alarms")
    if alarms:
        quads = ", ".join(str(a["quad"]) for a in alarms)
        print(f"warning: {len(alarms)} healthy quads were taken for failed (quads {quads}, the first at t = "
              f"{min(a['detected'] for a in alarms):.2f} s); their references braked to a stop: raise "
              f"fault_detection.error or velocity_error", file=sys.stderr)
    safety = summary.get("safety")
    if safety:
        print(f"  safety layer: intervened {100 * safety['intervening_share']:.1f} % of the time (largest "
              f"correction {safety['largest_correction']:.2f} m); references at least "
              f"{_metres(summary['reference_min_separation'])} apart (D = {safety['separation']:g} m) and "
              f"{_metres(summary['reference_min_obstacle_distance'])} off the cylinders (margin "
              f"{safety['margin']:.3g} m)")
    replay = summary.get("replay")
    if replay:
        deferred = replay["cloud_updates_deferred"] + replay["edge_updates_deferred"]
        print(f"  replay ({replay['plan']} view): {replay.get('html_bytes', 0) / 1e6:.1f} MB, "
              f"{replay['cloud_updates']} cloud and {replay['edge_updates']} edge snapshots"
              + (f", {deferred} more deferred by visualization.replay_mb_per_s" if deferred else ""))
    for name in summary["outputs"]:
        print(f"  wrote {pathlib.Path(out_dir) / name}")
    for name, problem in summary["write_errors"].items():
        print(f"error: could not write {pathlib.Path(out_dir) / name}: {problem} (the files listed above "
              f"are complete)", file=sys.stderr)
    if summary["error"]:
        print(f"error: the flight failed {summary['error']}", file=sys.stderr)
    if summary["stop_signal"]:
        print(f"interrupted by {summary['stop_signal']}: the outputs cover the {summary['simulated_time']:.2f} s "
              f"flown", file=sys.stderr)


def _metres(value):
    return "-" if value is None or not math.isfinite(value) else f"{value:.3f} m"
