"""``drake-vrb scenarios``: the scenarios, sweeps and formation libraries that ship with
drake-vrb, by the short names and paths every command takes from any folder."""

from drake_vrb.shipped import describe_shipped, shipped_files, shipped_relative

HEADINGS = {"scenario": "Scenarios (drake-vrb simulate / teleop / fly NAME)",
            "sweep": "Sweeps (drake-vrb sweep NAME)",
            "formation library": "Formation libraries (drake-vrb formations show / check NAME)"}


def add_arguments(parser):
    parser.add_argument("--paths", action="store_true", help="print where each file is installed")


def run(args):
    for kind, heading in HEADINGS.items():
        print(heading + ":")
        files = shipped_files(kind)
        rows = [(name, shipped_relative(path), describe_shipped(path) + (f"  [{path}]" if args.paths else ""))
                for name, path in files.items()]
        widths = [max(len(row[i]) for row in rows) for i in range(2)]
        for name, relative, title in rows:
            print(f"  {name:<{widths[0]}}  {relative:<{widths[1]}}  {title}")
        print()
    print("Any command takes these by short name or by their path above, from any folder "
          "(`drake-vrb simulate paper_exp2_obstacles`); a file of that name in the folder you are in comes first.")
    return 0
