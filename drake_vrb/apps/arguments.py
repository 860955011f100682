"""Command-line argument types shared by the commands, and the Meshcat they open.

Every type raises ``argparse.ArgumentTypeError`` with a message saying what was expected, so a
bad argument ends the command with argparse's usage line and exit code 2, never a traceback.
"""

import argparse
import math
import re
import sys

from pydrake.geometry import Meshcat, MeshcatParams

from drake_vrb.math.checks import TIME_LIMIT
from drake_vrb.mavlink.endpoints import EndpointError, check_listen_address, exposure_warning, is_loopback
from drake_vrb.monitoring.outputs import OutputDirError, check_output_dir
from drake_vrb.shipped import find_file


def _number(text, what):
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return value


def seconds(text):
    """A positive, finite number of seconds (at most 1e6)."""
    value = _number(text, f"a positive number of seconds up to {TIME_LIMIT:g}")
    if not 0 < value <= TIME_LIMIT:
        raise argparse.ArgumentTypeError(f"expected a positive number of seconds up to {TIME_LIMIT:g}, got {text!r}")
    return value


def fraction(text):
    """A number in [0, 1)."""
    value = _number(text, "a number in [0, 1)")
    if not 0 <= value < 1:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1), got {text!r}")
    return value


def integer_in(low, high):
    """The type of an integer in [low, high]."""
    def parse(text):
        if not re.fullmatch(r"[+-]?\d+", str(text).strip()):
            raise argparse.ArgumentTypeError(f"expected an integer in {low}..{high}, got {text!r}")
        value = int(text)
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"expected an integer in {low}..{high}, got {text!r}")
        return value
    parse.__name__ = "integer"
    return parse


def output_dir(text):
    """A folder a run can write into (``outputs.check_output_dir``)."""
    try:
        return check_output_dir(text)
    except OutputDirError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def memory_size(text):
    """Bytes from ``512M``, ``4G``, ``2.5GB`` or a plain number of bytes."""
    match = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*([kmgt]?)i?b?\s*", str(text).lower())
    if not match:
        raise argparse.ArgumentTypeError(f"expected a memory size such as 512M or 4G, got {text!r}")
    value = float(match.group(1)) * 1024 ** " kmgt".index(match.group(2) or " ")
    if value < 1e6:
        raise argparse.ArgumentTypeError(f"expected a memory size of at least 1M, got {text!r}")
    return value


def listen_address(text):
    """An IP address to listen on (``mavlink.endpoints.check_listen_address``)."""
    try:
        return check_listen_address(text)
    except EndpointError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def named_file(name, kind="scenario"):
    """The file a command was given (``drake_vrb.shipped.find_file``: a file here, else the
    shipped one of that path or short name, said on stderr). Raises InputFileError (a
    ValueError) naming the shipped files when there is none."""
    path, note = find_file(name, kind)
    if note:
        print(f"note: {note}", file=sys.stderr)
    return path


def add_run_arguments(parser, duration_help):
    """``--duration``, ``--out``, ``--no-replay``, ``--max-memory`` and ``--listen``: the options of
    every command that runs a swarm."""
    parser.add_argument("--duration", type=seconds, default=None, help=duration_help)
    parser.add_argument("--out", type=output_dir, default=None,
                        help="output directory (default: out/<scenario name>)")
    parser.add_argument("--no-replay", action="store_true",
                        help="do not record replay.html (saves the memory of the recording)")
    parser.add_argument("--max-memory", type=memory_size, default=None, metavar="SIZE",
                        help="refuse a run whose estimated memory exceeds SIZE, e.g. 4G (default: the memory "
                             "available)")
    parser.add_argument("--listen", type=listen_address, default=None, metavar="ADDRESS",
                        help="address the Meshcat page (and MAVLink input) listen on; default 127.0.0.1 "
                             "(this machine only); 0.0.0.0 exposes them to the network (see docs/security.md)")


MESHCAT_EXPOSED = ("watch the swarm and press the page's buttons (formation changes; with --input keyboard "
                   "or gamepad, fly it)")


def open_meshcat(listen=None):
    """A Meshcat for a live view, listening on loopback unless ``listen`` names another address
    (then a warning says what that exposes and how to reach the page safely)."""
    host = listen or "127.0.0.1"
    meshcat = Meshcat(MeshcatParams(host=host))
    if not is_loopback(host):
        port = meshcat.port()
        print(exposure_warning(
            "the Meshcat page", f"{host}:{port}", MESHCAT_EXPOSED,
            f"Safer: keep the default (loopback) and tunnel from your computer: ssh -N -L "
            f"{port}:127.0.0.1:{port} USER@THIS_MACHINE, then open http://localhost:{port}"), file=sys.stderr)
    return meshcat
