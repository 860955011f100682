"""``drake-vrb`` command line: one sub-command per module, each imported only when used.

Exit codes: 0 success, 1 a failed run, 2 bad input, 128 + the signal number when interrupted
(130 Ctrl-C, 143 SIGTERM, 129 SIGHUP). No traceback reaches the user: an unexpected error is
reported in one line (``DRAKE_VRB_DEBUG=1`` shows the traceback).
"""

import argparse
import importlib
import os
import signal
import sys

from drake_vrb.monitoring.interrupts import (
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    StopOnSignals,
    interrupted_exit_code,
    raise_on_stop_signals,
    signal_name,
)

# sub-command -> module defining ``add_arguments(parser)`` and ``run(args) -> int``.
COMMANDS = {
    "simulate": ("drake_vrb.apps.simulate", "simulate a scenario headless or in Meshcat; writes replay, log and plots"),
    "teleop": ("drake_vrb.apps.teleop", "fly a scenario live from a gamepad, joystick, keyboard or MAVLink"),
    "formations": ("drake_vrb.apps.formations", "show or check a formation library"),
    "sweep": ("drake_vrb.apps.sweep", "run a sweep file's runs on Ray (local or a cluster); writes a table and plots"),
    "example": ("drake_vrb.apps.example", "fly one quad along a minimum-snap trajectory"),
    "vehicles": ("drake_vrb.apps.vehicles", "serve N simulated PX4 / ArduPilot quadrotors over MAVLink"),
    "fly": ("drake_vrb.apps.fly", "fly a scenario's swarm on MAVLink vehicles (PX4 offboard, ArduPilot guided)"),
    "scenarios": ("drake_vrb.apps.scenarios", "list the shipped scenarios, sweeps and formation libraries"),
    "analyze": ("drake_vrb.apps.analyze", "linearize the swarm loop: modes, bandwidth, disturbances, rate limits"),
}


def _main(argv, module):
    parser = argparse.ArgumentParser(prog="drake-vrb", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (_, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text)
        if module is not None and argv[0] == name:
            module.add_arguments(p)
    args = parser.parse_args(argv)
    return module.run(args) or 0


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    # Import only the module of the requested command (pydrake imports are slow), with stop
    # signals held until the import is done: an interruption inside a pybind11 module's
    # initialization would surface as an ImportError.
    with StopOnSignals("the start-up", announce=False) as starting:
        try:    # the kernels' settings (DRAKE_VRB_KERNELS, DRAKE_VRB_THREADS) first: bad ones are bad input
            importlib.import_module("drake_vrb.math.compiled")
        except ValueError as error:
            _report(f"drake-vrb: {error}")
            return EXIT_BAD_INPUT
        try:
            module = importlib.import_module(COMMANDS[argv[0]][0]) if argv and argv[0] in COMMANDS else None
        except (ImportError, KeyboardInterrupt):
            if not starting.requested:
                raise
            module = None
    if starting.requested:
        return _interrupted(starting.signum)
    try:
        with raise_on_stop_signals():  # SIGTERM and SIGHUP end the start-up like Ctrl-C, with a message
            return _main(argv, module)
    except KeyboardInterrupt as interrupt:  # also RunInterrupted (SIGTERM, SIGHUP)
        return _interrupted(getattr(interrupt, "signum", signal.SIGINT))
    except BrokenPipeError:  # stdout closed early (e.g. piped into head)
        _silence_stdout()
        return EXIT_FAILED
    except Exception as error:  # noqa: BLE001 -- the last resort: one line, not a traceback
        if os.environ.get("DRAKE_VRB_DEBUG"):
            raise
        _report(f"drake-vrb: internal error: {type(error).__name__}: {error} (DRAKE_VRB_DEBUG=1 shows the "
                f"traceback; please report it)")
        return EXIT_FAILED


def _interrupted(signum):
    _report(f"drake-vrb: interrupted by {signal_name(signum)}")
    return interrupted_exit_code(signum)


def _report(message):
    try:
        print(message, file=sys.stderr)
    except OSError:
        pass


def _silence_stdout():
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


if __name__ == "__main__":
    sys.exit(main())
