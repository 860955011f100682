"""Benchmark of formation planning: transformations at any size, and a request in a live session.

Prints, on this machine:
  * building all 20 transformations of formations/five_quads.yaml (target < 50 ms);
  * per N (default 200, 1000, 2000, 5000, 10000): a fresh transformation (letters "M" -> "S" at
    rest) and an interrupted one (replanned at 0.3 T from the moving jets to "L"), wall and CPU
    seconds, split into assignment / collision check / layering, the peak memory the plan took
    (resident set above the level before it), the minimum separation and its proven lower
    bound; targets: fresh N = 5000 < 1 s, N = 10000 < 3 s, interrupted within twice that;
  * the assignment's quality for N <= --quality-max: its total squared distance against scipy's
    exact ``linear_sum_assignment`` (and the N epsilon bound of the epsilon-optimal auction);
  * with --live N: a ``drake-vrb teleop`` session of N quads (headless, real-time rate, replay
    recorded) whose operator presses a formation button at 2 s and another mid-transformation
    at 8 s: the real-time factor per half second around each request, with the planning latency
    of the library and with 0 (planned in the simulation step) for comparison.

Letters are generated here (triangular lattice, 1.0 m pitch; not timed). Run:
    python benchmarks/bench_formations.py [--sizes 200 1000 5000] [--live 5000]
"""

import argparse
import os
import pathlib
import tempfile
import time

import numpy as np
from scipy.optimize import linear_sum_assignment

from drake_vrb import formations as F
from drake_vrb.formations.assignment import assign_min_sum, squared_costs

REPO = pathlib.Path(__file__).resolve().parent.parent
SAFETY = 0.6


def best_of(function, repeats):
    """Minimum wall time (s) of `repeats` calls and the last result."""
    best, result = np.inf, None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        best = min(best, time.perf_counter() - start)
    return best, result


def resident_mb(field):
    """VmRSS or VmHWM (peak) of this process, MB (Linux)."""
    for line in pathlib.Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) / 1024
    return float("nan")


def measured(function):
    """(result or TransformationError, wall s, CPU s, peak MB above the resident level before)."""
    pathlib.Path("/proc/self/clear_refs").write_text("5")  # reset the peak (VmHWM) to now
    before = resident_mb("VmRSS")
    wall, cpu = time.perf_counter(), time.process_time()
    try:
        result = function()
    except F.TransformationError as error:
        result = error
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return result, wall, cpu, resident_mb("VmHWM") - before


def letters(n, text):
    return F.Formation(text, F.generators.text_points(text, n, 1.0, method="lattice"), SAFETY, edges=[])


def plan_row(label, n, result, wall, cpu, memory):
    if isinstance(result, F.TransformationError):
        return f"{n:>6} {label:<12} {wall:7.3f} {cpu:7.3f} {'':>23} {memory:7.0f}  failed: {str(result)[:120]}"
    info = result.planning_info
    return (f"{n:>6} {label:<12} {wall:7.3f} {cpu:7.3f} {info['assign_s']:7.3f} {info['check_s']:7.3f} "
            f"{info['layering_s']:7.3f} {memory:7.0f} {result.min_separation:8.4f} "
            f"{result.min_separation_lower_bound:8.4f} {info['rounds']:>6} {info['conflicts']:>6}")


def plan_table(sizes, duration):
    print(f"{'N':>6} {'plan':<12} {'wall s':>7} {'cpu s':>7} {'assign':>7} {'check':>7} {'layer':>7} "
          f"{'peak MB':>7} {'min sep':>8} {'lower bd':>8} {'rounds':>6} {'confl.':>6}")
    for n in sizes:
        a, b, c = (letters(n, text) for text in "MSL")
        fresh, *figures = measured(lambda: F.plan_transformation(a, b, duration))
        print(plan_row("fresh M->S", n, fresh, *figures), flush=True)
        if isinstance(fresh, F.TransformationError):
            continue
        jets = fresh.jet(0.3 * duration)
        print(plan_row("0.3T -> L", n, *measured(lambda: F.plan_transformation(jets, c, duration))), flush=True)


def quality_table(sizes):
    print(f"\n{'N':>6} {'pair':<6} {'auction s':>9} {'LSA s':>7} {'auction cost':>14} {'optimum':>14} "
          f"{'gap':>9} {'N eps':>8} {'tau':>8}")
    for n in sizes:
        for pair in ("MS", "SL"):
            a, b = (letters(n, text).positions for text in pair)
            start = time.process_time()
            auction = assign_min_sum(a, b)
            auction_s = time.process_time() - start
            cost = squared_costs(a, b)
            start = time.process_time()
            rows, cols = linear_sum_assignment(cost)
            lsa_s = time.process_time() - start
            optimum = float(cost[rows, cols].sum())
            print(f"{n:>6} {pair[0]}->{pair[1]:<3} {auction_s:9.3f} {lsa_s:7.3f} {auction.cost:14.4f} {optimum:14.4f} "
                  f"{auction.cost - optimum:9.2e} {n * auction.epsilon:8.1e} {auction.tau:8.1e}", flush=True)


def live_session(n, latency, folder):
    """A teleop session of ``n`` quads with button presses at 2 s and 8 s: (t, wall) polls."""
    from drake_vrb.apps import teleop
    from drake_vrb.operator_input import live
    from drake_vrb.scenario import load_scenario

    folder.mkdir(parents=True, exist_ok=True)
    library = folder / "letters.yaml"
    lines = [f"num_quads: {n}", f"safety_diameter: {SAFETY}", "transformation_duration: 16.0"]
    if latency is not None:
        lines.append(f"planning_latency: {latency}")
    lines.append("formations:")
    for text in ("VRB", "MSL", "DRAKE"):
        lines.append(f"  - {{name: {text}, generator: {{kind: text, text: {text}, spacing: 1.0}}, edges: []}}")
    library.write_text("\n".join(lines) + "\n")
    scenario_file = folder / "scenario.yaml"
    scenario_file.write_text(f"""num_quads: {n}
formations: {library.name}
initial_formation: VRB
initial_vrb: {{position: [0.0, 0.0, 30.0], yaw: 0.0}}
duration: 14.0
rates: {{controller: 0.015625, planning: 0.015625}}
visualization: {{edges: false, period: 0.5}}
""")
    scenario = load_scenario(scenario_file)
    polls = []

    class Operator(live.LiveOperatorSource):
        """Sticks neutral; formation 1 at 2 s, formation 2 at 8 s (mid-transformation)."""

        def _poll(self, t):
            polls.append((t, time.perf_counter()))
            k = round(t / self.period)
            pressed = [1] if k == round(2.0 / self.period) else [2] if k == round(8.0 / self.period) else []
            return live.PollResult(command=np.zeros(4), pressed=pressed)

    source = Operator(scenario.library.names, period=scenario.config.rates.planning)
    summary = teleop.run_teleop(scenario, source, folder / "out", duration=14.0, realtime=True, progress=False)
    return np.array(polls), summary


def live_table(n):
    print(f"\nLive session, N = {n}: real-time factor per 0.5 s of simulated time (requests at 2 s, 8 s)")
    with tempfile.TemporaryDirectory() as tmp:
        for latency in (None, 0.0):
            polls, summary = live_session(n, latency, pathlib.Path(tmp) / f"latency_{latency}")
            t, wall = polls[:, 0], polls[:, 1]
            edges = np.arange(0.5, t[-1] + 1e-9, 0.5)
            index = np.searchsorted(t, edges)
            rates = np.diff(edges) / np.diff(wall[np.minimum(index, len(t) - 1)])
            label = "library latency" if latency is None else "latency 0 (in the step)"
            late = summary.get("formation_plans_late", [])
            print(f"  {label}: accepted {summary['formation_requests_accepted']}, late plans {late}, "
                  f"failed {len(summary['formation_requests_failed'])}, whole run {summary['real_time_factor']:.2f}x")
            print("    t (s)  " + " ".join(f"{e:5.1f}" for e in edges[1:]))
            print("    RTF    " + " ".join(f"{r:5.2f}" for r in rates), flush=True)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[200, 1000, 2000, 5000, 10000])
    parser.add_argument("--quality-max", type=int, default=2000)
    parser.add_argument("--duration", type=float, default=20.0, help="transformation duration T (s)")
    parser.add_argument("--live", type=int, default=None, help="also measure a live session of this size")
    args = parser.parse_args()

    five = F.FormationLibrary.load(os.path.join(REPO, "formations", "five_quads.yaml"))

    def all_twenty():
        five._cache.clear()  # time the planning, not the cache
        return five.transformations()

    seconds, transformations = best_of(all_twenty, 5)
    print(f"N=5     all {len(transformations)} transformations: {1e3 * seconds:7.1f} ms  (target < 50 ms)\n")
    plan_table(args.sizes, args.duration)
    quality_table([n for n in args.sizes if n <= args.quality_max])
    if args.live:
        live_table(args.live)


if __name__ == "__main__":
    main()
