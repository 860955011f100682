"""Timing of ``drake-vrb analyze``'s analysis, stage by stage, on the shipped scenarios.

Run: python benchmarks/bench_analysis.py [--no-packed]

For the paper's five-quad Experiment I and its 200-quad letters, prints the seconds taken by
the trim, the linearization (and its state count), the eigenvalues (block by block), the
frequency responses, the margins and the packed-formation study, and the total. The analysis
runs with numpy's BLAS on one thread, as the command does.
"""

import argparse
import time

from threadpoolctl import threadpool_limits

from drake_vrb.analysis import report
from drake_vrb.scenario import load_scenario, shipped_file


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--no-packed", action="store_true", help="skip the packed-formation study")
    args = parser.parse_args()
    for name in ("diagrams/paper_exp1_five_quads.yaml", "diagrams/paper_200_msl.yaml"):
        scenario = load_scenario(shipped_file(name))
        marks = [("start", time.perf_counter())]

        def log(line, marks=marks):
            marks.append((line, time.perf_counter()))

        with threadpool_limits(limits=1, user_api="blas"):
            result, _ = report.analyze(scenario, packed=not args.no_packed, log=log)
        end = time.perf_counter()
        print(f"{name}: {result['num_quads']} quads, {result['states']} states")
        for (label, t0), (_, t1) in zip(marks, marks[1:] + [("end", end)]):
            print(f"  {t1 - t0:7.2f} s  after '{label}'")
        print(f"  {end - marks[0][1]:7.2f} s  total")


if __name__ == "__main__":
    main()
