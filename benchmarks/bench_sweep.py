"""Benchmark of `drake-vrb sweep`: runs per minute against the number of Ray workers (1, 2) for
short five-quad runs (the obstacle experiment, 5 s simulated, random sessions so that every
run differs), with no replay and no per-run plots, as the command runs them.

For each worker count it prints the local Ray start-up time, the first batch (one run per
worker: the workers import pydrake first) and the steady rate over the next runs. The machine's
other load shows in these numbers: read them as one measurement.

Run: python benchmarks/bench_sweep.py [--runs 12] [--duration 5]
"""

import argparse
import pathlib
import tempfile
import threading
import time

from drake_vrb.studies.plan import expand
from drake_vrb.studies.results import ResultStore
from drake_vrb.studies.runner import ray_session, run_sweep
from drake_vrb.studies.sweep_file import load_sweep

REPO = pathlib.Path(__file__).resolve().parent.parent
SWEEP = """
scenario: {repo}/diagrams/paper_exp2_obstacles.yaml
sessions: {{count: {count}, first_seed: {seed}, duration: {duration}, num_requests: [0, 1]}}
"""


def runs_of(folder, count, seed, duration):
    path = folder / f"sweep_{seed}.yaml"
    path.write_text(SWEEP.format(repo=REPO, count=count, seed=seed, duration=duration))
    sweep = load_sweep(path)
    return sweep, expand(sweep)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=12, help="timed runs per worker count")
    parser.add_argument("--duration", type=float, default=5.0, help="s simulated per run")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        folder = pathlib.Path(scratch)
        print(f"{args.runs} runs of 5 quads, {args.duration:g} s simulated each, no replay or plots")
        print("workers  Ray start  first batch  steady: runs/min  s per run  simulated s per wall s")
        for workers in (1, 2):
            start = time.perf_counter()
            with ray_session(workers=workers) as capacity:
                started = time.perf_counter() - start
                store = ResultStore(folder / f"out_{workers}")
                sweep, warmup = runs_of(folder, workers, 1000 * workers, args.duration)
                start = time.perf_counter()
                run_sweep(warmup, store, sweep.outputs, capacity=capacity, stop=threading.Event(), progress=False)
                first = time.perf_counter() - start
                sweep, timed = runs_of(folder, args.runs, 0, args.duration)
                start = time.perf_counter()
                counts = run_sweep(timed, store, sweep.outputs, capacity=capacity, stop=threading.Event(),
                                   progress=False)
                wall = time.perf_counter() - start
            assert counts == {"ok": args.runs}, counts
            print(f"{workers:7d}  {started:8.1f} s  {first:10.1f} s  {60 * args.runs / wall:16.1f}  "
                  f"{wall / args.runs:9.2f}  {args.runs * args.duration / wall:23.1f}")


if __name__ == "__main__":
    main()
