"""One quadrotor flies a minimum-snap trajectory through keyframes.

Same as ``drake-vrb example``; see ``drake_vrb/apps/example.py``. Usage::

    python examples/single_quad_minsnap.py [--out out/single_quad] [--meshcat] [--duration 13]
"""

import argparse
import sys

from drake_vrb.apps import example as example_single_quad


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    example_single_quad.add_arguments(parser)
    return example_single_quad.run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
