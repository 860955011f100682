"""``drake-vrb`` command line: one sub-command per module, each imported only when used."""

import argparse
import importlib
import sys

# sub-command -> module defining ``add_arguments(parser)`` and ``run(args) -> int``.
COMMANDS = {
    "simulate": ("drake_vrb.apps.simulate", "simulate a scenario headless or in Meshcat; writes replay, log and plots"),
    "teleop": ("drake_vrb.apps.teleop", "fly a scenario live from a gamepad, joystick, keyboard or MAVLink"),
    "formations": ("drake_vrb.apps.formations", "show or check a formation library"),
    "example": ("drake_vrb.apps.example", "fly one quad along a minimum-snap trajectory"),
    "vehicles": ("drake_vrb.apps.vehicles", "serve N simulated PX4 / ArduPilot quadrotors over MAVLink"),
    "fly": ("drake_vrb.apps.fly", "fly a scenario's swarm on MAVLink vehicles (PX4 offboard, ArduPilot guided)"),
}


def main(argv=None):
    parser = argparse.ArgumentParser(prog="drake-vrb", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    modules = {}
    argv = sys.argv[1:] if argv is None else list(argv)
    for name, (module_name, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text)
        # Import only the module of the requested command (pydrake imports are slow).
        if argv and argv[0] == name:
            modules[name] = importlib.import_module(module_name)
            modules[name].add_arguments(p)
    args = parser.parse_args(argv)
    return modules[args.command].run(args) or 0


if __name__ == "__main__":
    sys.exit(main())
