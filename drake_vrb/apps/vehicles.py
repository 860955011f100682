"""``drake-vrb vehicles``: N simulated MAVLink quadrotors that real ground stations (MAVSDK,
MAVProxy, QGroundControl) and ``drake-vrb fly`` can fly.

    drake-vrb vehicles --count N [--autopilot px4|ardupilot] [--base-port P] [--speedup K]
                       [--home LAT,LON,ALT] [--spacing M] [--gcs-port P] [--listen ADDRESS]
                       [--param NAME=VALUE ...] [--signing-key FILE [--allow-unsigned]]
                       [--environment PRESET [--environment-seed N]] [--duration S] [--out DIR]

Vehicle i (system id i + 1) listens on UDP P + 40 + i and sends to P + i (P + 9 for i > 9), and
talks to ground stations from P + 4030 + i to the GCS port (PX4's SITL ports for P = 14540, the
default); docs/vehicles.md explains the layout. Each vehicle takes a geofence uploaded over the
mission protocol and acts on a breach with its GF_ACTION / FENCE_ACTION (``--param
FENCE_ENABLE=1`` for ArduPilot, whose fence is off by default). Ctrl-C (or ``--duration``) stops;
``--out DIR`` then holds ``vehicles.json`` (per vehicle: mode, arming, failsafes, fence items and
breaches, messages and link counters) and ``vehicles_log.npz`` (the airframes' simulated true
states: ``t`` (T,), ``states`` (T, N, 12) world ENU, Drake's quadrotor state layout).
``--environment`` flies the airframes in one of the scenario presets (``indoor_mocap``,
``outdoor_gps``; docs/scenarios.md): wind, aerodynamics, motors and model error act on them,
and their controllers and telemetry report the estimate.
"""

import json
import logging
import pathlib
import signal
import sys

import numpy as np

from drake_vrb.environment.presets import PRESETS
from drake_vrb.mavlink.link import LOOPBACK
from drake_vrb.mavlink.link_signing import LinkSigning
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.vehicles.simulated import (
    DEFAULT_HOME,
    PX4_BASE_PORT,
    PX4_GCS_PORT,
    VEHICLE_PERIOD,
    PortLayout,
    SimulatedVehicles,
    vehicle_environment,
)


def parse_home(text):
    """``LAT,LON,ALT`` (degrees, degrees, m AMSL) -> tuple; ValueError naming the problem."""
    try:
        lat, lon, alt = (float(part) for part in str(text).split(","))
    except ValueError:
        raise ValueError(f"--home {text!r}: expected LAT,LON,ALT such as 47.397742,8.545594,488") from None
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and np.isfinite(alt)):
        raise ValueError(f"--home {text!r}: latitude must be in [-90, 90], longitude in [-180, 180]")
    return lat, lon, alt


def parse_parameters(items):
    """``["NAME=VALUE", ...]`` -> ``{NAME: float}``; ValueError naming a malformed item."""
    out = {}
    for item in items:
        name, _, value = str(item).partition("=")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise ValueError(f"--param {item!r}: expected NAME=NUMBER such as COM_OF_LOSS_T=3") from None
    return out


def add_arguments(parser):
    parser.add_argument("--count", type=int, default=1, help="number of vehicles (system ids 1..N)")
    parser.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4",
                        help="MAVLink flavour: PX4 (offboard) or ArduCopter (guided); default px4")
    parser.add_argument("--base-port", type=int, default=PX4_BASE_PORT,
                        help=f"UDP port the first vehicle sends to (default {PX4_BASE_PORT}, as PX4 SITL)")
    parser.add_argument("--gcs-port", type=int, default=PX4_GCS_PORT,
                        help=f"ground-station port every vehicle also sends to (default {PX4_GCS_PORT}; 0 = none)")
    parser.add_argument("--speedup", type=float, default=1.0,
                        help="run the vehicles' clock K times faster than real time (default 1)")
    parser.add_argument("--home", default=",".join(str(v) for v in DEFAULT_HOME),
                        help="LAT,LON,ALT of vehicle 1's spawn point, the world origin (default PX4's)")
    parser.add_argument("--spacing", type=float, default=2.0, help="m between spawn points (default 2)")
    parser.add_argument("--listen", default=LOOPBACK,
                        help="address to bind and send to (default 127.0.0.1: this computer only)")
    parser.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                        help="set an autopilot parameter at boot (repeatable), e.g. COM_OF_LOSS_T=3")
    parser.add_argument("--signing-key", default=None,
                        help="MAVLink 2 signing key file (owner-only permissions): sign every link, refuse "
                             "unsigned, wrongly signed and replayed messages")
    parser.add_argument("--allow-unsigned", action="store_true",
                        help="with --signing-key: still accept (and count) unsigned messages")
    parser.add_argument("--environment", choices=PRESETS, default="ideal",
                        help="fly in this environment preset (wind, aerodynamics, motors, model error, sensing; "
                             "default ideal)")
    parser.add_argument("--environment-seed", type=int, default=0, help="seed of the environment (default 0)")
    parser.add_argument("--duration", type=float, default=None, help="stop after S simulated seconds")
    parser.add_argument("--out", default=None, help="write vehicles.json and vehicles_log.npz here on exit")


def run(args):
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        home = parse_home(args.home)
        if args.speedup <= 0 or not np.isfinite(args.speedup):
            raise ValueError(f"--speedup: expected a positive number, got {args.speedup}")
        if args.duration is not None and not args.duration > 0:
            raise ValueError(f"--duration: expected a positive number of seconds, got {args.duration}")
        if args.allow_unsigned and not args.signing_key:
            raise ValueError("--allow-unsigned needs --signing-key")
        signing = None
        if args.signing_key:
            signing = LinkSigning.from_key_file(args.signing_key, allow_unsigned=args.allow_unsigned)
        if not 0 <= args.environment_seed <= 10 ** 9:
            raise ValueError(f"--environment-seed: expected 0..1e9, got {args.environment_seed}")
        environment = vehicle_environment(args.environment, QuadrotorParams(), VEHICLE_PERIOD, args.count,
                                          args.environment_seed)
        vehicles = SimulatedVehicles(
            args.count, args.autopilot, PortLayout(args.base_port, args.gcs_port), home, args.spacing,
            host=args.listen, signing=signing, parameters=parse_parameters(args.param),
            signing_factory=lambda key: LinkSigning(key, allow_unsigned=args.allow_unsigned), environment=environment)
    except (ValueError, OSError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(f"drake-vrb vehicles: {args.count} simulated {args.autopilot} quadrotors at "
          f"{args.speedup:g}x real time" + (", signed links" if signing else "")
          + (f", environment {args.environment}" if environment else ""), flush=True)
    for line in vehicles.port_lines():
        print("  " + line, flush=True)
    print("  Ctrl-C stops", flush=True)
    signal.signal(signal.SIGTERM, lambda *_: vehicles.stop())  # a terminated server still writes --out
    try:
        simulated, wall = vehicles.run(args.duration, args.speedup)
    finally:
        vehicles.close()
    print(f"simulated {simulated:.1f} s in {wall:.1f} s wall ({simulated / max(wall, 1e-9):.2f}x real time)")
    if args.out:
        out = pathlib.Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        summary = vehicles.summary()
        summary["wall_time"] = wall
        (out / "vehicles.json").write_text(json.dumps(summary, indent=2) + "\n")
        t, states = vehicles.true_states()
        np.savez_compressed(out / "vehicles_log.npz", t=t, states=states, system_ids=np.array(vehicles.system_ids))
        print(f"  wrote {out / 'vehicles.json'} and {out / 'vehicles_log.npz'}")
    return 0
