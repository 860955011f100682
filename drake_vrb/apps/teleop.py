"""``drake-vrb teleop``: fly a scenario's swarm live, in real time, as one Virtual Rigid Body.

    drake-vrb teleop [SCENARIO] --input {gamepad,joystick,keyboard,mavlink}
                     [--joystick-device DEV] [--joystick-mapping {extreme3dpro,gamepad}]
                     [--mavlink-endpoint URL] [--stale-timeout S] [--deadzone D]
                     [--duration S] [--out DIR]

Builds the chosen live operator source (``drake_vrb.operator_input``), plugs it into the swarm
diagram in place of the scenario's scripted operator and runs ``simulation.run_simulation`` at
real-time rate with a Meshcat viewer (the URL is printed).  The formations of the scenario's library are
bound to device buttons (docs/teleop.md) and shown as Meshcat buttons.  Ctrl-C (or
``--duration``) ends the session; ``--out DIR`` then holds what ``simulate`` writes (replay.html,
log.npz, summary.json, plots) plus

* ``operator.yaml`` -- the session's operator input as an ``operator:`` section
  (``OperatorScript``, "hold" at the source period), and
* ``scenario.yaml`` -- the scenario file with that operator section (and absolute paths), so
  ``drake-vrb simulate DIR/scenario.yaml --out DIR2`` replays the flight exactly.

The measured real-time factor is reported; a warning says so when the simulation could not
keep real time (the input is sampled in simulated time, so a slow run feels sluggish).
"""

import logging
import math
import pathlib
import sys

from pydrake.common.yaml import yaml_dump, yaml_dump_typed, yaml_load
from pydrake.geometry import StartMeshcat

from drake_vrb.apps.simulate import print_summary
from drake_vrb.operator_input import live_mavlink, live_meshcat, live_pygame
from drake_vrb.operator_input.live import key_label
from drake_vrb.operator_input.scripted import OperatorScript, load_operator_yaml
from drake_vrb.scenario import ScenarioError, load_scenario, resolve_path, shipped_file
from drake_vrb.simulation import run_simulation

DEFAULT_SCENARIO = "diagrams/paper_exp1_five_quads.yaml"  # resolved by scenario.shipped_file
INPUTS = ("gamepad", "joystick", "keyboard", "mavlink")
REALTIME_WARNING_THRESHOLD = 0.95


def default_scenario_path():
    return shipped_file(DEFAULT_SCENARIO)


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
    parser.add_argument("--mavlink-endpoint", default="udpin:0.0.0.0:14550",
                        help="pymavlink connection string (default udpin:0.0.0.0:14550; with "
                             "QGroundControl on this machine use udpout:127.0.0.1:14550)")
    parser.add_argument("--stale-timeout", type=float, default=0.5,
                        help="s without valid input before the sticks ramp to neutral (default 0.5)")
    parser.add_argument("--deadzone", type=float, default=0.05,
                        help="stick deadzone for gamepad/joystick (default 0.05)")
    parser.add_argument("--duration", type=float, default=None,
                        help="simulated seconds (default: until Ctrl-C)")
    parser.add_argument("--out", default=None, help="output directory (default out/teleop_<scenario>)")


def make_source(kind, scenario, *, meshcat=None, joystick_device="0",
                joystick_mapping="extreme3dpro", mavlink_endpoint="udpin:0.0.0.0:14550",
                stale_timeout=0.5, deadzone=0.05, **kwargs):
    """The live operator source ``kind`` (one of INPUTS) for ``scenario``: polled at the
    scenario's planning rate, formation buttons from ``scenario.operator.formation_buttons``.
    ``meshcat`` is required for gamepad and keyboard and, when given, also shows one button per
    formation for the other inputs.  Extra ``kwargs`` go to the source's constructor."""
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
        return live_mavlink.MavlinkManualControlSource(names, endpoint=mavlink_endpoint,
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
               progress=True):
    """Fly ``scenario`` with the live ``source``; write simulate's outputs (with operator.yaml)
    plus scenario.yaml into ``out_dir``.  Returns simulate's summary, with ``replay_scenario``
    added.  ``duration`` None = until Ctrl-C."""
    out_dir = pathlib.Path(out_dir)
    try:
        summary = run_simulation(scenario, out_dir, meshcat=meshcat, realtime=realtime,
                                 duration=math.inf if duration is None else duration,
                                 operator_source=source, progress=progress)
    finally:
        source.close()
    script = load_operator_yaml(summary["operator_yaml"])
    write_replay_scenario(scenario, script, out_dir / "scenario.yaml", summary["simulated_time"])
    summary["replay_scenario"] = str(out_dir / "scenario.yaml")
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
        print(f"  MAVLink: listening on {source.endpoint} (system id {source.system_id}); "
              "MANUAL_CONTROL x = pitch, y = roll, r = yaw, z = climb (500 = hold)")
    label = "bit" if kind == "mavlink" else "button"
    print("  formations: " + ", ".join(f"{label} {b} = {n}" for b, n in zip(source.formation_buttons, names)))


def run(args):
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    path = pathlib.Path(args.scenario) if args.scenario else default_scenario_path()
    try:
        scenario = load_scenario(path)
    except ScenarioError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    out_dir = pathlib.Path(args.out) if args.out else pathlib.Path("out") / f"teleop_{path.stem}"

    meshcat = StartMeshcat()
    try:
        source = make_source(args.input, scenario, meshcat=meshcat,
                             joystick_device=args.joystick_device,
                             joystick_mapping=args.joystick_mapping,
                             mavlink_endpoint=args.mavlink_endpoint,
                             stale_timeout=args.stale_timeout, deadzone=args.deadzone)
    except (ImportError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(f"drake-vrb teleop: {scenario.num_quads} quads, open {meshcat.web_url()} in a browser")
    _print_bindings(args.input, source)
    print("  Ctrl-C ends the session" + (f" (or after {args.duration} s)" if args.duration else ""))
    summary = run_teleop(scenario, source, out_dir, meshcat=meshcat, duration=args.duration)
    print_summary(summary, out_dir)
    print(f"  wrote {summary['operator_yaml']}")
    print(f"  wrote {summary['replay_scenario']} (replay: drake-vrb simulate {summary['replay_scenario']})")
    if summary["input_rejected"]:
        print(f"  rejected {summary['input_rejected']} invalid input samples (NaN or out of range)")
    rate = summary["real_time_factor"]
    if rate < REALTIME_WARNING_THRESHOLD:
        print(f"warning: the simulation could not keep real time: {rate:.2f}x (sticks and "
              f"staleness run in simulated time, so the swarm responded {1 / max(rate, 1e-9):.1f}x "
              "slower than the wall clock); try fewer quads or slower rates", file=sys.stderr)
    else:
        print(f"  kept real time (measured real-time factor {rate:.2f})")
    if summary["error"]:
        print(f"error: the session stopped early: {summary['error']}", file=sys.stderr)
        return 1
    return 0
