"""``drake-vrb simulate``: run a scenario, then write the replay, the log, the summary and plots
(:mod:`drake_vrb.simulation`)."""

import dataclasses
import pathlib
import sys

from pydrake.geometry import StartMeshcat

from drake_vrb.scenario import PLANTS, PlantKind, ScenarioError, load_scenario, shipped_file
from drake_vrb.simulation import OUTPUT_FILES, run_simulation

DEFAULT_SCENARIO = "diagrams/paper_200_msl.yaml"  # resolved by scenario.shipped_file


def add_arguments(parser):
    parser.add_argument("scenario", nargs="?", default=None,
                        help=f"scenario YAML (default: {DEFAULT_SCENARIO}, the paper's 200-quad run)")
    parser.add_argument("--duration", type=float, default=None, help="simulated seconds (default: the scenario's)")
    parser.add_argument("--out", default=None, help="output directory (default: out/<scenario name>)")
    parser.add_argument("--meshcat", action="store_true", help="also show the run live in Meshcat (prints the URL)")
    parser.add_argument("--realtime", action="store_true", help="run at real-time rate")
    parser.add_argument("--plant", choices=PLANTS, default=None,
                        help="override the scenario's plant: the vectorized plant (RK4 fast path or "
                             "continuous) or N Drake QuadrotorPlants")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args):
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
        scenario = dataclasses.replace(scenario, plant=PlantKind(args.plant))
    out_dir = pathlib.Path(args.out) if args.out else pathlib.Path("out") / path.stem
    meshcat = StartMeshcat() if args.meshcat else None
    summary = run_simulation(scenario, out_dir, meshcat=meshcat, realtime=args.realtime,
                             duration=args.duration, progress=not args.no_progress)
    print_summary(summary, out_dir)
    if meshcat is not None and sys.stdin.isatty():
        input("Meshcat is still serving the last frame; press Enter to quit.")
    if summary["error"]:
        print(f"error: the simulation stopped early: {summary['error']}", file=sys.stderr)
        return 1
    return 0


def print_summary(summary, out_dir):
    print(f"simulated {summary['simulated_time']:.2f} s of {summary['num_quads']} quads in "
          f"{summary['wall_time']:.1f} s ({summary['real_time_factor']:.1f}x real time)"
          + (" -- interrupted" if summary["interrupted"] else ""))
    print(f"  min obstacle clearance {summary['min_obstacle_clearance']:.3f} m, min separation "
          f"{summary['min_separation']:.3f} m, collisions {summary['collisions']}, RMS tracking error "
          f"{summary['rms_tracking_error'] * 100:.2f} cm, rotor saturation steps {summary['rotor_saturation_steps']}")
    replay = summary.get("replay")
    if replay:
        deferred = replay["cloud_updates_deferred"] + replay["edge_updates_deferred"]
        print(f"  replay ({replay['plan']} view): {replay.get('html_bytes', 0) / 1e6:.1f} MB, "
              f"{replay['cloud_updates']} cloud and {replay['edge_updates']} edge snapshots"
              + (f", {deferred} more deferred by visualization.replay_mb_per_s" if deferred else ""))
    for name in OUTPUT_FILES:
        print(f"  wrote {pathlib.Path(out_dir) / name}")
