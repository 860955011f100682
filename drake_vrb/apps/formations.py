"""``drake-vrb formations show FILE [-o out.png]`` and ``drake-vrb formations check FILE``.

``show`` draws the paper's Fig. 4 for any library: one panel per formation (top view in the VRB
x-y plane, x right, y up; a 3-D panel for formations with z extent such as the Pyramid), one
colour per quad, the safety circles (diameter = safety diameter) and the neighbour edges in
magenta. ``check`` plans every transformation of the library and prints its duration, minimum
separation (pair and time) and whether it is collision-free; the exit status is 1 if any is not.
"""

import argparse
import pathlib
import sys

import numpy as np
from matplotlib import colormaps
from matplotlib.backend_bases import FigureCanvasBase
from matplotlib.collections import EllipseCollection, LineCollection

from drake_vrb.apps.arguments import integer_in, named_file, seconds
from drake_vrb.formations.formation import FormationError
from drake_vrb.formations.library import FormationLibrary
from drake_vrb.formations.transformation import TransformationError
from drake_vrb.math.bounded_yaml import InputFileError
from drake_vrb.monitoring.outputs import OutputDirError, check_output_dir

IMAGE_FORMATS = sorted(FigureCanvasBase.get_supported_filetypes())
MAX_DPI = 600


def image_file(text):
    """An image file name with a format matplotlib writes, in a folder that can be written."""
    path = pathlib.Path(text)
    suffix = path.suffix.lower().lstrip(".")
    if not text or path.name in ("", ".", "..") or suffix not in IMAGE_FORMATS:
        raise argparse.ArgumentTypeError(f"expected an image file name ending in one of "
                                         f"{', '.join('.' + f for f in IMAGE_FORMATS)}, got {text!r}")
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: is a folder, expected an image file name")
    try:
        check_output_dir(path.parent)
    except OutputDirError as e:
        raise argparse.ArgumentTypeError(f"{text}: {e}") from None
    return str(path)


def add_arguments(parser):
    sub = parser.add_subparsers(dest="formations_command", required=True)
    show = sub.add_parser("show", help="draw every formation of a library (the paper's Fig. 4)")
    show.add_argument("file", help="formation library YAML file")
    show.add_argument("-o", "--output", type=image_file,
                      help="write the figure to this image file instead of opening a window")
    show.add_argument("--dpi", type=integer_in(10, MAX_DPI), default=120,
                      help=f"resolution of the written image (10..{MAX_DPI}, default 120)")
    check = sub.add_parser("check", help="plan and collision-check every transformation of a library")
    check.add_argument("file", help="formation library YAML file")
    check.add_argument("--duration", type=seconds, default=None,
                       help="transformation duration in s (default: the file's transformation_duration)")


def _colours(n):
    cmap = colormaps["tab10" if n <= 10 else "turbo"]
    return [cmap(k if n <= 10 else k / max(n - 1, 1)) for k in range(n)]


def draw_library(library, figure=None):
    """Draw ``library`` (a FormationLibrary) into a matplotlib figure and return the figure."""
    import matplotlib.pyplot as plt  # after _show chose the backend

    m = len(library)
    cols = min(m, 5)
    rows = -(-m // cols)
    if figure is None:
        figure = plt.figure(figsize=(3.6 * cols, 3.8 * rows))
    colours = _colours(library.num_quads)
    for k, formation in enumerate(library):
        p = formation.positions
        d = formation.safety_diameter
        small = formation.num_quads <= 20
        if formation.is_planar:
            ax = figure.add_subplot(rows, cols, k + 1)
            segments = p[formation.edges][:, :, :2]
            ax.add_collection(LineCollection(segments, colors="magenta", linewidths=1.0 if small else 0.5, zorder=1))
            ax.add_collection(EllipseCollection(np.full(len(p), d), np.full(len(p), d), 0.0, units="xy",
                                                offsets=p[:, :2], offset_transform=ax.transData,
                                                facecolors="none", edgecolors="black",
                                                linewidths=0.6 if small else 0.3, zorder=2))
            ax.scatter(p[:, 0], p[:, 1], c=colours, s=40 if small else 6, zorder=3)
            ax.set_aspect("equal")
            margin = d
            ax.set_xlim(p[:, 0].min() - margin, p[:, 0].max() + margin)
            ax.set_ylim(p[:, 1].min() - margin, p[:, 1].max() + margin)
            ax.set_xlabel("x (m)")
            ax.set_ylabel("y (m)")
            ax.grid(True, linewidth=0.3)
        else:
            ax = figure.add_subplot(rows, cols, k + 1, projection="3d")
            for i, j in formation.edges:
                ax.plot(*p[[i, j]].T, color="magenta", linewidth=1.0 if small else 0.5)
            ring = np.linspace(0, 2 * np.pi, 48)
            for point in p:  # safety circles drawn in the horizontal plane of each quad
                ax.plot(point[0] + d / 2 * np.cos(ring), point[1] + d / 2 * np.sin(ring),
                        np.full_like(ring, point[2]), color="black", linewidth=0.5)
            ax.scatter(*p.T, c=colours, s=40 if small else 6, depthshade=False)
            span = np.ptp(p, axis=0).max() / 2 + d
            centre = (p.max(axis=0) + p.min(axis=0)) / 2
            for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
                setter(c - span, c + span)
            ax.set_box_aspect((1, 1, 1))
            ax.set_xlabel("x (m)")
            ax.set_ylabel("y (m)")
            ax.set_zlabel("z (m)")
        ax.set_title(f"{formation.name}  (N={formation.num_quads})")
    figure.suptitle(f"{library.source}: {m} formations, safety diameter {library.safety_diameter:g} m")
    figure.tight_layout()
    return figure


def _show(args, library):
    import matplotlib
    if args.output:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure = draw_library(library)
    output = args.output
    if not output and not matplotlib.get_backend().lower().startswith(("qt", "tk", "gtk", "wx", "macosx")):
        # No screen (a headless machine): plt.show() would show nothing, so write a file instead.
        output = pathlib.Path(library.source).with_suffix(".png").name
        print(f"no interactive display; writing the figure to {output} (choose a file with -o)")
    if output:
        try:
            figure.savefig(output, dpi=args.dpi)
        except (OSError, ValueError) as e:  # a full disk; an image too large for the format
            print(f"error: could not write {output}: {e}", file=sys.stderr)
            return 1
        print(f"wrote {output} ({len(library)} formations)")
    else:
        plt.show()
    return 0


def _check(args, library):
    duration = library.transformation_duration if args.duration is None else args.duration
    print(f"{library.source}: {len(library)} formations of {library.num_quads} quads, "
          f"{len(library) * (len(library) - 1)} transformations of {duration:g} s, "
          f"safety diameter {library.safety_diameter:g} m")
    failures = 0
    for a in library.names:
        for b in library.names:
            if a == b:
                continue
            try:
                t = library.transformation(a, b, duration)
            except TransformationError as e:
                failures += 1
                print(f"  {a} -> {b}: duration {duration:g} s, NOT collision-free: {e}")
                continue
            layered = int(np.count_nonzero(t.layer_offsets))
            how = f", {layered} quads layered vertically" if layered else ""
            print(f"  {a} -> {b}: duration {t.duration:g} s, min separation {t.min_separation:.3f} m "
                  f"(quads {t.min_separation_pair[0]}, {t.min_separation_pair[1]} at t = "
                  f"{t.min_separation_time:.2f} s), collision-free: {'yes' if t.collision_free else 'NO'}{how}")
            failures += not t.collision_free
    print(f"{failures} transformation(s) not collision-free" if failures else "all transformations collision-free")
    return 1 if failures else 0


def run(args):
    try:
        library = FormationLibrary.load(named_file(args.file, "formation library"))
    except (FormationError, InputFileError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.formations_command == "show":
        return _show(args, library)
    return _check(args, library)
