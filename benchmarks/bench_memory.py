"""Peak memory of ``drake-vrb simulate`` against the estimate that gates runs
(``drake_vrb.monitoring.resources.estimate_memory``): each case runs in its own process and its
peak resident set comes from ``os.wait4``. The estimate should be at or above the measured peak
(it refuses runs; a low estimate lets a run be killed by the kernel instead).

Run:  python benchmarks/bench_memory.py [--quick]
"""

import argparse
import os
import pathlib
import subprocess
import sys
import tempfile

from drake_vrb.monitoring.resources import estimate_memory
from drake_vrb.scenario import load_scenario

REPO = pathlib.Path(__file__).resolve().parent.parent

GRID = """
num_quads: {n}
formations: {library}
initial_vrb: {{position: [0.0, 0.0, 3.0], yaw: 0.0}}
obstacles: [{{center: [60.0, 5.0], radius: 1.5}}]
operator:
  joystick: [[0.0, 0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.5, 0.0, 0.0]]
  formation_requests: [{{time: 0.5, formation: B}}]
rates: {{controller: 0.015625, planning: 0.015625}}
visualization: {{edges: {edges}, period: 0.0625}}
"""

LIBRARY = """
num_quads: {n}
safety_diameter: 0.6
transformation_duration: 8.0
formations:
  - {{name: A, generator: {{kind: grid, spacing: 1.0}}}}
  - {{name: B, generator: {{kind: grid, spacing: 1.2}}}}
"""


def grid_scenario(folder, n, edges=False):
    library = folder / f"grid_{n}.yaml"
    library.write_text(LIBRARY.format(n=n))
    path = folder / f"scenario_grid_{n}_{edges}.yaml"
    path.write_text(GRID.format(n=n, library=library, edges=str(edges).lower()))
    return path


def peak_rss(argv):
    """Peak resident set (bytes) of one child process running ``argv``."""
    child = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(child.pid, 0)
    if status != 0:
        raise RuntimeError(f"{' '.join(argv)} failed: {child.stderr.read().decode()[-500:]}")
    return usage.ru_maxrss * 1024


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="only the small cases")
    args = parser.parse_args()
    folder = pathlib.Path(tempfile.mkdtemp(prefix="bench-memory-"))
    cases = [(REPO / "diagrams" / "paper_exp2_obstacles.yaml", 20.0, True),
             (REPO / "diagrams" / "paper_200_msl.yaml", 10.0, True),
             (REPO / "diagrams" / "paper_200_msl.yaml", 40.0, True),
             (REPO / "diagrams" / "paper_200_msl.yaml", 40.0, False)]
    if not args.quick:
        cases += [(grid_scenario(folder, 1000), 10.0, True), (grid_scenario(folder, 1000), 10.0, False),
                  (grid_scenario(folder, 1000, edges=True), 10.0, True),
                  (grid_scenario(folder, 2000), 20.0, True)]
    print(f"{'scenario':<28} {'N':>5} {'s':>5} {'replay':>6} {'estimate':>9} {'measured':>9} {'ratio':>6}  parts")
    for path, duration, replay in cases:
        scenario = load_scenario(path)
        estimate = estimate_memory(scenario, duration, replay=replay)
        argv = [sys.executable, "-m", "drake_vrb.apps.cli", "simulate", str(path), "--duration", str(duration),
                "--out", str(folder / "out"), "--no-progress"] + ([] if replay else ["--no-replay"])
        measured = peak_rss(argv)
        print(f"{path.name:<28} {scenario.num_quads:>5} {duration:>5g} {str(replay):>6} "
              f"{estimate.total / 1e6:>7.0f}MB {measured / 1e6:>7.0f}MB {estimate.total / measured:>6.2f}  "
              f"{estimate.describe()}", flush=True)


if __name__ == "__main__":
    main()
