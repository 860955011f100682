"""Render the swarm diagram that ``build_swarm_diagram`` makes, with Drake's own Graphviz
export (``System.GetGraphvizString``), to ``docs/swarm_diagram.svg``.

Needs Graphviz's ``dot`` (Debian: ``apt-get install graphviz``).

Run:  python docs/render_diagram.py [SCENARIO] [--out docs/swarm_diagram.svg]
"""

import argparse
import pathlib
import shutil
import subprocess
import sys

from drake_vrb.diagram import build_swarm_diagram
from drake_vrb.scenario import load_scenario, shipped_file

HERE = pathlib.Path(__file__).resolve().parent


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("scenario", nargs="?", default=str(shipped_file("diagrams/paper_exp2_obstacles.yaml")))
    parser.add_argument("--out", default=str(HERE / "swarm_diagram.svg"))
    args = parser.parse_args()
    if shutil.which("dot") is None:
        sys.exit("error: Graphviz's 'dot' is not installed (apt-get install graphviz)")
    diagram = build_swarm_diagram(load_scenario(args.scenario))
    # Depth 1: the stages as boxes with their ports, not the internals of sub-diagrams.
    dot = diagram.GetGraphvizString(max_depth=1)
    svg = subprocess.run(["dot", "-Tsvg"], input=dot, capture_output=True, text=True, check=True).stdout
    pathlib.Path(args.out).write_text(svg)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
