"""The randomized safety batteries: seeded random operator sessions at default settings, run
on a local Ray like ``drake-vrb sweep``.

* ``diagrams/sweeps/safety_battery.yaml`` (the default): 5, 50 and 200 quads in the ideal
  world, random sticks or full stick straight at a cylinder, random formation requests,
  cylinders placed on the path flown in a dry run;
* ``--real-world``: ``diagrams/sweeps/real_world_battery.yaml``, 5 and 50 quads in the
  indoor_mocap and outdoor_gps environments, with the throttle held down, fenced in under a
  ceiling, among boxes, spheres and crossing movers, and with quads that fail.

It prints one row per family: cases, collisions, ground contacts and fence breaches (flown),
the worst REFERENCE margins (what the safety layer guarantees: pair separation minus its
separation, distance to an obstacle minus its margin; "mover lost": the runs where a mover or a
failed quad came at a quad faster than braking keeps it off, outside the guarantee's
assumptions), the worst FLOWN
figures (body to obstacle, centre to centre), the largest tracking error against the tracking
tube's allowance and the runs that stayed inside the tube's bounds, healthy quads taken for
failed ("false alarms"), how often the layer intervened, its largest correction, and the
real-time factor.

    python benchmarks/bench_safety.py                 # all 86 sessions (several minutes)
    python benchmarks/bench_safety.py --real-world    # the 54 real-world sessions
    python benchmarks/bench_safety.py --per-family 1  # one session per family
    python benchmarks/bench_safety.py --out DIR --resume
    python benchmarks/bench_safety.py --step-cost [--threads 1 2]   # the filter's step alone, N = 200 .. 10000

Needs the [sweep] extra (Ray, pyarrow). Exit status 1 if any session collided or the references
broke the guarantee.
"""

import argparse
import json
import math
import pathlib
import sys
import threading
import time

import numpy as np
from bench_swarm import load, machine
from pydrake.math import RollPitchYaw

from drake_vrb.geometry.shapes import ShapeSpec
from drake_vrb.geometry.world import World
from drake_vrb.math import compiled
from drake_vrb.monitoring.world_clearance import shape_figures
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.safety.filter import SafetyParams, safety_constants
from drake_vrb.safety.step import filter_step
from drake_vrb.studies.plan import expand
from drake_vrb.studies.results import ResultStore, table_rows
from drake_vrb.studies.runner import ray_session, run_sweep
from drake_vrb.studies.sweep_file import load_sweep

REPO = pathlib.Path(__file__).resolve().parents[1]
BATTERY = REPO / "diagrams" / "sweeps" / "safety_battery.yaml"
REAL_WORLD = REPO / "diagrams" / "sweeps" / "real_world_battery.yaml"
TOLERANCE = 1e-6  # m, round-off in the logged references


def family_figures(rows):
    """Aggregate figures of one family's rows (dicts of results.table_rows)."""
    def worst(name, pick=min):
        values = [row[name] for row in rows if isinstance(row.get(name), (int, float))]
        return pick(values) if values else math.nan

    def mean(name):
        values = [row[name] for row in rows if isinstance(row.get(name), (int, float))]
        return sum(values) / len(values) if values else math.nan

    return {
        "cases": len(rows),
        "not ok": sum(row["status"] != "ok" for row in rows),
        "collisions": sum(int(row.get("collisions") or 0) for row in rows),
        "ground": sum(int(row.get("ground_contacts") or 0) for row in rows),
        "fence": sum(int(row.get("fence_breaches") or 0) for row in rows),
        "ref sep - D": min(row["reference_min_separation"] - row["safety.separation"] for row in rows),
        "ref obst - margin": min(obstacle_margin(row) for row in rows),
        # runs where a mover (or a failed quad) came at a quad faster than braking keeps it off:
        # outside the guarantee's assumptions, so a margin broken there does not fail the battery
        "mover lost": sum(bool(row.get("safety.mover_lost")) for row in rows),
        "unexplained": sum(obstacle_margin(row) < -TOLERANCE and not row.get("safety.mover_lost") for row in rows),
        "false alarms": sum(len(json.loads(row.get("false_alarms") or "[]")) for row in rows),
        "flown clearance": worst("min_obstacle_clearance"),
        "flown sep": worst("min_separation"),
        "track peak": worst("tube.peak_tracking_error", max),
        "allowance": worst("tube.allowances.pair"),
        "tube held": sum(bool(row.get("tube.held")) for row in rows),
        "intervening": mean("safety.intervening_share"),
        "largest corr": worst("safety.largest_correction", max),
        "violations": sum(int(row.get("safety.violations") or 0) for row in rows),
        "RTF": mean("real_time_factor"),
    }


def obstacle_margin(row):
    return (row["reference_min_obstacle_distance"] or math.inf) - row["safety.margin"]


COLUMNS = (("cases", "d"), ("not ok", "d"), ("collisions", "d"), ("ground", "d"), ("fence", "d"),
           ("ref sep - D", ".3f"), ("ref obst - margin", ".3f"), ("mover lost", "d"), ("flown clearance", ".3f"),
           ("flown sep", ".3f"), ("track peak", ".3f"), ("allowance", ".3f"), ("tube held", "d"),
           ("false alarms", "d"), ("intervening", ".1%"), ("largest corr", ".2f"), ("violations", "d"),
           ("RTF", ".2f"))


def print_table(table):
    width = max(len(name) for name in table)
    print(f"{'family':<{width}}  " + "  ".join(name for name, _ in COLUMNS))
    for family, figures in table.items():
        cells = [f"{figures[name]:>{len(name)}{fmt}}" for name, fmt in COLUMNS]
        print(f"{family:<{width}}  " + "  ".join(cells))


def step_costs(sizes=(200, 1000, 5000, 10000), seconds=4.0, period=1.0 / 64.0, threads=(None,)):
    """Microseconds per tick of ``filter_step`` for a square grid of N quads at 1.2 m spacing
    flying at 2 m/s into a row of cylinders it must part round (the nominal goes straight
    through them): the first second is free flight, then the filter intervenes. Each size on
    each of ``threads`` (None: all cores); the median tick of each phase and the slowest."""
    c = safety_constants(SafetyParams(), QuadrotorParams.drake_default(), 0.6, period)
    print(f"{machine()}; {load()}")
    print(f"{'N':>6}  {'threads':>7}  {'free us/tick':>12}  {'intervening us/tick':>19}  {'slowest us':>10}  "
          f"{'quads braked (peak)':>19}")
    for n, count in ((n, count) for n in sizes for count in threads):
        compiled.set_num_threads(count)
        side = int(math.ceil(math.sqrt(n)))
        xs, ys = np.meshgrid(np.arange(side) * 1.2, np.arange(side) * 1.2, indexing="ij")
        start = np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, 2.0)], 1)[:n]
        width = side * 1.2
        front = start[:, 0].max() + 3.0
        obstacles = np.array([[front, y, 0.8] for y in np.arange(1.0, width, 4.0)])
        x = np.zeros((n, 5, 3))
        x[:, 0] = start
        nominal, memory = x.copy(), None
        free, busy, peak = [], [], 0
        for k in range(1, int(seconds / period) + 1):
            t, previous = k * period, nominal
            nominal = np.zeros_like(previous)           # 2 m/s^2 along +x for 1 s, then 2 m/s
            nominal[:, 0] = start
            nominal[:, 0, 0] += t * t if t <= 1.0 else 2.0 * t - 1.0
            nominal[:, 1, 0] = 2.0 * min(t, 1.0)
            nominal[:, 2, 0] = 2.0 if t <= 1.0 else 0.0
            tick = time.perf_counter()
            x, mode, stats, memory = filter_step(x, previous, nominal, obstacles, c, memory)
            cost = 1e6 * (time.perf_counter() - tick)
            (busy if mode.any() else free).append(cost)
            peak = max(peak, int(mode.astype(bool).sum()))
        print(f"{n:>6}  {compiled.num_threads():>7}  {np.median(free) if free else math.nan:>12.0f}  "
              f"{np.median(busy) if busy else math.nan:>19.0f}  {max(free + busy):>10.0f}  {peak:>19}")
    print(load())


def random_shapes(rng, count, lo, hi):
    """``count`` random boxes, spheres, capsules and ellipsoids (posed) in the box ``[lo, hi]``."""
    specs = []
    for k in range(count):
        kind = ("box", "sphere", "capsule", "ellipsoid")[k % 4]
        size = {"box": rng.uniform(0.3, 1.2, 3), "sphere": [rng.uniform(0.2, 0.6), 0.0, 0.0],
                "capsule": [rng.uniform(0.1, 0.3), rng.uniform(0.5, 1.5), 0.0],
                "ellipsoid": rng.uniform(0.2, 0.7, 3)}[kind]
        specs.append(ShapeSpec(kind, rng.uniform(lo, hi), RollPitchYaw(rng.uniform(-np.pi, np.pi, 3)).ToRotationMatrix()
                               .matrix(), np.asarray(size, float), name=f"{kind} {k}"))
    return specs


def shape_costs(sizes=(200, 1000, 5000), counts=(10, 100), seconds=3.0, period=1.0 / 64.0):
    """Microseconds per tick of ``filter_step`` and of the clearance figures of all quads against
    all shapes (``monitoring.world_clearance``) for a square grid of N quads at 1.2 m spacing
    flying at 2 m/s through K random boxes, spheres, capsules and ellipsoids strewn over the
    grid's path (the first second is free of them)."""
    c = safety_constants(SafetyParams(), QuadrotorParams.drake_default(), 0.6, period)
    print(f"{'N':>6}  {'K':>4}  {'filter us/tick':>14}  {'intervening ticks':>17}  {'clearance us/sample':>19}")
    rng = np.random.default_rng(0)
    for n in sizes:
        side = int(math.ceil(math.sqrt(n)))
        xs, ys = np.meshgrid(np.arange(side) * 1.2, np.arange(side) * 1.2, indexing="ij")
        start = np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, 2.0)], 1)[:n]
        width = side * 1.2
        for count in counts:
            world = World.make(np.zeros((0, 3)), random_shapes(rng, count, [width + 2.0, 0.0, 1.0],
                                                                [width + 2.0 + 2.0 * seconds, width, 3.0]))
            x = np.zeros((n, 5, 3))
            x[:, 0] = start
            nominal, memory, costs, busy = x.copy(), None, [], 0
            for k in range(1, int(seconds / period) + 1):
                t, previous = k * period, nominal
                nominal = np.zeros_like(previous)
                nominal[:, 0] = start
                nominal[:, 0, 0] += t * t if t <= 1.0 else 2.0 * t - 1.0
                nominal[:, 1, 0] = 2.0 * min(t, 1.0)
                nominal[:, 2, 0] = 2.0 if t <= 1.0 else 0.0
                tick = time.perf_counter()
                x, mode, _, memory = filter_step(x, previous, nominal, world.table, c, memory)
                costs.append(1e6 * (time.perf_counter() - tick))
                busy += bool(mode.any())
            tick = time.perf_counter()
            shape_figures(x[None, :, 0], world.table, world.groups, QuadrotorParams.drake_default().radius)
            clearance = 1e6 * (time.perf_counter() - tick)
            print(f"{n:>6}  {count:>4}  {np.median(costs):>14.0f}  {busy:>17}  {clearance:>19.0f}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--per-family", type=int, default=None, help="run only the first K sessions of each family")
    parser.add_argument("--workers", type=int, default=None, help="runs at once (default: one per core)")
    parser.add_argument("--out", default="out/bench_safety", help="output directory (runs and table)")
    parser.add_argument("--resume", action="store_true", help="keep the results already in --out")
    parser.add_argument("--step-cost", action="store_true", help="time the filter's step alone and exit")
    parser.add_argument("--threads", type=int, nargs="*", default=[None],
                        help="--step-cost on each of these thread counts (default: all cores)")
    parser.add_argument("--shape-cost", action="store_true",
                        help="time the filter's step and the clearance figures among random shapes and exit")
    parser.add_argument("--real-world", action="store_true", help="the real-world battery (indoor_mocap, outdoor_gps)")
    args = parser.parse_args(argv)
    if args.step_cost:
        step_costs(threads=args.threads)
        return 0
    if args.shape_cost:
        shape_costs()
        return 0

    sweep = load_sweep(REAL_WORLD if args.real_world else BATTERY)
    runs = expand(sweep)
    if args.per_family is not None:
        runs = [run for family in sweep.families
                for run in [r for r in runs if r.family == family.name][:args.per_family]]
    store = ResultStore(pathlib.Path(args.out))
    if store.has_results() and not args.resume:
        print(f"error: {args.out} holds results; pass --resume or another --out", file=sys.stderr)
        return 2
    todo = [run for run in runs if not store.is_done(run.key)]
    if todo:
        with ray_session(None, args.workers) as capacity:
            run_sweep(todo, store, sweep.outputs, capacity=capacity, stop=threading.Event(), progress=True)
    rows, _ = table_rows(runs, store)
    families = dict.fromkeys(run.family for run in runs)
    table = {name: family_figures([row for row in rows if row["family"] == name]) for name in families}
    table["all"] = family_figures(rows)
    print_table(table)
    total = table["all"]
    broken = (total["collisions"] or total["ground"] or total["fence"] or total["not ok"] or total["violations"]
              or total["ref sep - D"] < -TOLERANCE or total["unexplained"])
    return 1 if broken else 0


if __name__ == "__main__":
    sys.exit(main())
