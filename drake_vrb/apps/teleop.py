"""``drake-vrb teleop``: fly a scenario's swarm live, in real time, as one Virtual Rigid Body.

    drake-vrb teleop [SCENARIO] --input {gamepad,joystick,keyboard,mavlink}
                     [--joystick-device DEV] [--joystick-mapping {extreme3dpro,gamepad}]
                     [--mavlink-endpoint URL] [--signing-key FILE] [--allow-sysid ID]
                     [--stale-timeout S] [--deadzone D] [--listen ADDRESS]
                     [--duration S] [--out DIR] [--no-replay] [--max-memory SIZE]

Builds the chosen live operator source (``drake_vrb.operator_input``), plugs it into the swarm
diagram in place of the scenario's scripted operator and runs ``simulation.run_simulation`` at
real-time rate with a Meshcat viewer (the URL is printed).  The formations of the scenario's library are
bound to device buttons (docs/teleop.md) and shown as Meshcat buttons.  Ctrl-C, SIGTERM, SIGHUP
(or ``--duration``) end the session; ``--out DIR`` then holds what ``simulate`` writes (summary.json,
log.npz, plots, replay.html) plus

* ``operator.yaml`` -- the session's operator input as an ``operator:`` section
  (``OperatorScript``, "hold" at the source period), and
* ``scenario.yaml`` -- the scenario file with that operator section (and absolute paths), so
  ``drake-vrb simulate DIR/scenario.yaml --out DIR2`` replays the flight exactly.

The Meshcat page and the MAVLink input listen on loopback unless ``--listen`` (or the endpoint)
says otherwise; ``--signing-key`` and ``--allow-sysid`` restrict who may fly (docs/security.md).
The measured real-time factor is reported; a warning says so when the simulation could not
keep real time (the input is sampled in simulated time, so a slow run feels sluggish).
"""

import argparse
import logging
import math
import pathlib
import sys

from pydrake.common.yaml import yaml_dump, yaml_dump_typed, yaml_load

from drake_vrb.apps.arguments import add_run_arguments, fraction, integer_in, named_file, open_meshcat, seconds
from drake_vrb.apps.simulate import error, print_summary
from drake_vrb.math.bounded_yaml import InputFileError
from drake_vrb.mavlink.endpoints import EndpointError, exposure_warning, listen_endpoint, parse_endpoint
from drake_vrb.mavlink.signing import SigningKeyError, load_signing_key
from drake_vrb.monitoring.outputs import OutputDirError
from drake_vrb.monitoring.resources import RunTooLarge
from drake_vrb.operator_input import live_mavlink, live_meshcat, live_pygame
from drake_vrb.operator_input.live import key_label
from drake_vrb.operator_input.scripted import OperatorScript
from drake_vrb.scenario import ScenarioError, load_scenario, resolve_path, shipped_file
from drake_vrb.simulation import exit_code, run_simulation

DEFAULT_SCENARIO = "diagrams/paper_exp1_five_quads.yaml"  # resolved by scenario.shipped_file
INPUTS = ("gamepad", "joystick", "keyboard", "mavlink")
REALTIME_WARNING_THRESHOLD = 0.95
MAVLINK_PORT = 14550
MAVLINK_EXPOSED = "send MANUAL_CONTROL and fly the swarm"


def default_scenario_path():
    return shipped_file(DEFAULT_SCENARIO)


def endpoint(text):
    try:
        return parse_endpoint(text)
    except EndpointError as problem:
        raise argparse.ArgumentTypeError(str(problem)) from None


def signing_key(text):
    try:
        return load_signing_key(text)
    except SigningKeyError as problem:
        raise argparse.ArgumentTypeError(str(problem)) from None


def add_arguments(parser):
    parser.add_argument("scenario", nargs="?", default=None,
                        help=f"scenario YAML (default: {DEFAULT_SCENARIO})")
    parser.add_argument("--input", choices=INPUTS, default="keyboard",
                        help="gamepad: browser Gamepad API via Meshcat; joystick: USB stick via "
                             "pygame; keyboard: Meshcat keys; mavlink: MANUAL_CONTROL "
                             "(QGroundControl). Default: keyboard")
    parser.add_argument("--joystick-device", default="0",
                        help="joystick index or (part of) its name (default 0)")
    parser.add_argument("--joystick-mapping", choices=("extreme3dpro", "gamepad"),
                        default="extreme3dpro", help="axis mapping of --input joystick")
    parser.add_argument("--mavlink-endpoint", type=endpoint, default=None,
                        help=f"MAVLink connection (default udpin:127.0.0.1:{MAVLINK_PORT}, or the --listen "
                             f"address; with QGroundControl on this machine use udpout:127.0.0.1:{MAVLINK_PORT})")
    parser.add_argument("--signing-key", type=signing_key, default=None, metavar="FILE",
                        help="MAVLink 2 signing key file (mode 600): accept only MANUAL_CONTROL signed with "
                             "it (docs/security.md)")
    parser.add_argument("--allow-sysid", type=integer_in(1, 255), action="append", default=None, metavar="ID",
                        help="ground-station system id allowed to fly (repeatable; default: the first valid "
                             "sender owns the session until it goes stale)")
    parser.add_argument("--stale-timeout", type=seconds, default=0.5,
                        help="s without valid input before the sticks ramp to neutral (default 0.5)")
    parser.add_argument("--deadzone", type=fraction, default=0.05,
                        help="stick deadzone for gamepad/joystick, in [0, 1) (default 0.05)")
    add_run_arguments(parser, "simulated seconds (default: until Ctrl-C)")


def make_source(kind, scenario, *, meshcat=None, joystick_device="0",
                joystick_mapping="extreme3dpro", mavlink_endpoint=live_mavlink.DEFAULT_ENDPOINT,
                stale_timeout=0.5, deadzone=0.05, **kwargs):
    """The live operator source ``kind`` (one of INPUTS) for ``scenario``: polled at the
    scenario's planning rate, formation buttons from ``scenario.operator.formation_buttons``.
    ``meshcat`` is required for gamepad and keyboard and, when given, also shows one button per
    formation for the other inputs.  Extra ``kwargs`` go to the source's constructor (e.g.
    ``signing_key`` and ``allowed_system_ids`` for mavlink)."""
    config = scenario.config
    names = scenario.library.names
    common = dict(period=config.rates.planning, stale_timeout=stale_timeout,
                  formation_buttons=list(config.operator.formation_buttons) or None, **kwargs)
    if kind in ("gamepad", "keyboard") and meshcat is None:
        raise ValueError(f"--input {kind} needs a Meshcat")
    if kind == "gamepad":
        return live_meshcat.MeshcatGamepadSource(meshcat, names, deadzone=deadzone, **common)
    if kind == "keyboard":
        return live_meshcat.MeshcatKeyboardSource(meshcat, names, **common)
    if kind == "joystick":
        device = int(joystick_device) if str(joystick_device).isdigit() else joystick_device
        return live_pygame.PygameJoystickSource(names, device=device, mapping=joystick_mapping,
                                                deadzone=deadzone, meshcat=meshcat, **common)
    if kind == "mavlink":
        return live_mavlink.MavlinkManualControlSource(names, endpoint=str(mavlink_endpoint),
                                                       meshcat=meshcat, **common)
    raise ValueError(f"--input: expected one of {list(INPUTS)}, got {kind!r}")


def write_replay_scenario(scenario, script, path, duration):
    """Write the scenario file of ``scenario`` with ``script`` as its operator section, the
    formation library as an absolute path and ``duration``: a file ``drake-vrb simulate`` can
    replay from anywhere."""
    source = scenario.source
    if not pathlib.Path(source).is_file():
        raise ValueError("write_replay_scenario: the scenario was not loaded from a file")
    raw = yaml_load(filename=str(source))
    raw["operator"] = yaml_load(data=yaml_dump_typed(script, schema=OperatorScript))
    raw["formations"] = str(resolve_path(scenario.base_dir, scenario.config.formations).resolve())
    raw["duration"] = float(duration)
    pathlib.Path(path).write_text(
        f"# Replay of a drake-vrb teleop session of {source}\n" + yaml_dump(raw))


def run_teleop(scenario, source, out_dir, *, meshcat=None, duration=None, realtime=True,
               progress=True, replay=True, memory_limit=None):
    """Fly ``scenario`` with the live ``source``; write simulate's outputs (with operator.yaml)
    plus scenario.yaml into ``out_dir``.  Returns simulate's summary, with ``replay_scenario``
    added (None if it could not be written).  ``duration`` None = until a stop signal (at most
    as long as fits in memory)."""
    out_dir = pathlib.Path(out_dir)
    extra = {}
    if pathlib.Path(scenario.source).is_file():
        extra["scenario.yaml"] = lambda path, summary, script: write_replay_scenario(
            scenario, script, path, summary["simulated_time"])
    try:
        summary = run_simulation(scenario, out_dir, meshcat=meshcat, realtime=realtime,
                                 duration=math.inf if duration is None else duration,
                                 operator_source=source, progress=progress, replay=replay,
                                 memory_limit=memory_limit, extra_outputs=extra)
    finally:
        source.close()
    written = "scenario.yaml" in summary["outputs"]
    summary["replay_scenario"] = str(out_dir / "scenario.yaml") if written else None
    return summary


def _print_bindings(kind, source):
    names = source.formation_names
    if kind == "keyboard":
        keys = ", ".join(label for label, *_ in live_meshcat.KEYBOARD_BINDINGS)
        print(f"  keys (click the Meshcat page first): {keys}, {live_meshcat.KEYBOARD_NEUTRAL[0]}")
        print("  formations: " + ", ".join(
            f"{key_label(live_meshcat.KEYBOARD_FORMATION_KEYCODES[k])} = {n}"
            for k, n in enumerate(names[:10])))
        return
    if kind == "gamepad":
        print("  gamepad (press a button on the Meshcat page so the browser sends it): left stick "
              "= yaw (x) / climb (y), right stick = roll (x) / pitch (y)")
    elif kind == "joystick":
        print(f"  joystick {source.device_name!r}: axes mapped as in docs/teleop.md")
    elif kind == "mavlink":
        who = (f"systems {source.allowed_system_ids}" if source.allowed_system_ids
               else "the first valid sender, until it goes stale")
        print(f"  MAVLink: {source.endpoint} (system id {source.system_id}; "
              f"{'signed messages only' if source.signed_link else 'UNSIGNED'}; flown by {who}); "
              "MANUAL_CONTROL x = pitch, y = roll, r = yaw, z = climb (500 = hold)")
    label = "bit" if kind == "mavlink" else "button"
    print("  formations: " + ", ".join(f"{label} {b} = {n}" for b, n in zip(source.formation_buttons, names)))


def print_input_report(summary):
    """The operator input's counters, exactly as ``summary.json`` holds them."""
    report = summary.get("operator_input") or {}
    if not report:
        return
    reasons = [f"{name} {report[name]}" for name in live_mavlink.REJECTION_REASONS if report.get(name)]
    print(f"  operator input: {report['messages_received']} messages received, {report['rejected']} rejected"
          + (f" ({', '.join(reasons)})" if reasons else ""))
    if report.get("owner"):
        print(f"  flown by system {report['owner']['system_id']} component {report['owner']['component_id']}"
              + (f", {report['owner_changes']} change(s) of operator" if report.get("owner_changes") else ""))


def run(args):
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        path = named_file(args.scenario) if args.scenario else default_scenario_path()
        scenario = load_scenario(path)
    except (ScenarioError, InputFileError) as problem:
        return error(problem)
    mavlink_options = {"--mavlink-endpoint": args.mavlink_endpoint, "--signing-key": args.signing_key,
                       "--allow-sysid": args.allow_sysid}
    given = [name for name, value in mavlink_options.items() if value is not None]
    if args.input != "mavlink" and given:
        return error(f"{', '.join(given)}: only for --input mavlink")
    out_dir = args.out or pathlib.Path("out") / f"teleop_{path.stem}"
    options = {}
    if args.input == "mavlink":
        try:
            default = None if args.mavlink_endpoint else listen_endpoint(MAVLINK_PORT, args.listen)
        except EndpointError as problem:
            return error(f"--listen: {problem}")
        options = dict(mavlink_endpoint=args.mavlink_endpoint or default, signing_key=args.signing_key,
                       allowed_system_ids=args.allow_sysid)
    meshcat = open_meshcat(args.listen)
    try:
        source = make_source(args.input, scenario, meshcat=meshcat, joystick_device=args.joystick_device,
                             joystick_mapping=args.joystick_mapping, stale_timeout=args.stale_timeout,
                             deadzone=args.deadzone, **options)
    except (ImportError, ValueError) as problem:
        return error(problem)
    if args.input == "mavlink" and source.endpoint.exposed:
        signed = ("only messages signed with --signing-key are obeyed" if source.signed_link
                  else "the link is NOT signed")
        print(exposure_warning(
            "the MAVLink operator input", f"{source.endpoint.host}:{source.endpoint.port}", MAVLINK_EXPOSED,
            f"Now {signed}. Sign the link (--signing-key, docs/security.md) and name the ground station "
            f"(--allow-sysid), or keep the default (loopback) and run the ground station on this machine."),
            file=sys.stderr)
    print(f"drake-vrb teleop: {scenario.num_quads} quads, open {meshcat.web_url()} in a browser")
    _print_bindings(args.input, source)
    print("  Ctrl-C ends the session" + (f" (or after {args.duration} s)" if args.duration else ""))
    try:
        summary = run_teleop(scenario, source, out_dir, meshcat=meshcat, duration=args.duration,
                             replay=not args.no_replay, memory_limit=args.max_memory)
    except (RunTooLarge, OutputDirError) as problem:
        return error(problem)
    print_summary(summary, out_dir)
    if summary["replay_scenario"]:
        print(f"  replay it: drake-vrb simulate {summary['replay_scenario']}")
    print_input_report(summary)
    rate = summary["real_time_factor"]
    if rate < REALTIME_WARNING_THRESHOLD:
        print(f"warning: the simulation could not keep real time: {rate:.2f}x (sticks and "
              f"staleness run in simulated time, so the swarm responded {1 / max(rate, 1e-9):.1f}x "
              "slower than the wall clock); try fewer quads or slower rates", file=sys.stderr)
    else:
        print(f"  kept real time (measured real-time factor {rate:.2f})")
    return exit_code(summary)
