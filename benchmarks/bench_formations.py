"""Benchmark of the formation library: planning time (CAPT assignment + collision check).

Prints, on this machine:
  * building all 20 transformations of formations/five_quads.yaml (target < 50 ms);
  * one 200-quad letter transformation M -> S of formations/msl_200.yaml (target < 200 ms), and an
    interrupted one (replanned from moving jets mid-transformation: Hermite + sampled check);
  * the same for N = 1000 (letters generated here, not timed with the planning).

Run: python benchmarks/bench_formations.py
"""

import os
import time

import numpy as np

from drake_vrb import formations as F

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def best_of(function, repeats):
    """Minimum wall time (s) of `repeats` calls and the last result."""
    best, result = np.inf, None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        best = min(best, time.perf_counter() - start)
    return best, result


def main():
    five = F.FormationLibrary.load(os.path.join(REPO, "formations", "five_quads.yaml"))

    def all_twenty():
        five._cache.clear()  # time the planning, not the cache
        return five.transformations()

    seconds, transformations = best_of(all_twenty, 5)
    print(f"N=5     all {len(transformations)} transformations: {1e3 * seconds:7.1f} ms  (target < 50 ms)")

    msl = F.FormationLibrary.load(os.path.join(REPO, "formations", "msl_200.yaml"))
    cases = [(200, msl["M"], msl["S"], msl["L"], msl.transformation_duration)]
    start = time.perf_counter()
    big = [F.from_text(letter, 1000, 1.0, safety_diameter=0.6) for letter in "MSL"]  # lattice method
    print(f"(N=1000 letters generated in {time.perf_counter() - start:.1f} s)")
    cases.append((1000, *big, 20.0))
    for n, a, b, c, duration in cases:
        seconds, t = best_of(lambda: F.plan_transformation(a, b, duration), 3)
        print(f"N={n:<5d} one transformation {a.name}->{b.name}: {1e3 * seconds:7.1f} ms  "
              f"min separation {t.min_separation:.3f} m (safety {b.safety_diameter:g} m)"
              + ("  (target < 200 ms)" if n == 200 else ""))
        jets = t.jet(0.3 * duration)
        seconds, t2 = best_of(lambda: F.plan_transformation(jets, c, duration), 2)
        print(f"N={n:<5d} interrupted at 0.3 T -> {c.name}: {1e3 * seconds:7.1f} ms  min separation "
              f"{t2.min_separation:.3f} m, {np.count_nonzero(t2.layer_offsets)} quads layered")
        seconds, _ = best_of(lambda: t.jet(0.5 * duration), 200)
        print(f"N={n:<5d} jet(t) evaluation: {1e6 * seconds:7.1f} us")


if __name__ == "__main__":
    main()
