"""``drake-vrb fly``: fly a scenario's swarm on MAVLink vehicles -- PX4 in offboard, ArduPilot in
guided, real or ``drake-vrb vehicles`` -- as one Virtual Rigid Body.

    drake-vrb fly SCENARIO --vehicles URL [--input {gamepad,joystick,keyboard,mavlink}]
                  [--rate HZ] [--duration S] [--out DIR] [--origin LAT,LON,ALT]
                  [--on-loss {continue,land}] [--discover-timeout S] [--signing-key FILE]
                  [--upload-fence | --no-upload-fence] [--fence-action {hold,return,land,warn}]

The session is the checked sequence of ``drake_vrb.vehicles.session`` (discover, preflight,
fence, assign, arm, takeoff, offboard, fly to the slots), then the swarm diagram runs in real
time with the plant replaced by ``MavlinkSwarm`` (targets at ``--rate`` Hz per vehicle, the state
from telemetry) and the operator flies: the scenario's script, or a live ``--input`` as in
``drake-vrb teleop``. At the end -- the duration, Ctrl-C, a failed step or a lost vehicle with ``--on-loss
land`` -- every vehicle flies back above its spawn point and lands.

``--vehicles``: comma-separated ``udpin:HOST:PORT[-LAST]`` (listen; PX4 SITL's vehicles send to
14540 + i, 14549 above instance 9) and ``udpout:HOST:PORT`` (send to a vehicle that listens).
Default ``udpin:127.0.0.1:14540-14549``. ``--out DIR`` holds what ``simulate`` writes for the
VRB phase (measured states: replay.html, log.npz, summary.json, plots) plus ``link_log.npz``
(every target sent and position received, world frame, wall time) and, in summary.json,
``session`` (steps, timings, assignment, lost vehicles), ``link`` (per vehicle: messages per
second, losses, round trips), ``telemetry`` (collisions and clearances of the whole session
measured from telemetry) and ``tracking`` (per vehicle RMS and max distance to the targets).

The flight volume: preflight refuses a vehicle that stands (or would take off) outside the
scenario's fences or ceiling. When the volume has a fence zone or a ceiling, the ``fence`` step
uploads it as every vehicle's own geofence (``--no-upload-fence`` skips it) with the breach action
``--fence-action`` (default hold: PX4 Hold, ArduCopter Brake), so that the autopilot is a backstop;
``session.fence`` in summary.json says what was uploaded and set, and what the autopilots
reported of their fences during the session.
"""

import argparse
import json
import logging
import math
import pathlib
import sys

import numpy as np
from pydrake.geometry import Meshcat, MeshcatParams

from drake_vrb.apps.arguments import named_file
from drake_vrb.apps.teleop import INPUTS, make_source
from drake_vrb.apps.vehicles import parse_home
from drake_vrb.diagram import initial_plant_state
from drake_vrb.mavlink.fence import ACTIONS, has_fence
from drake_vrb.mavlink.link import parse_udp_endpoints
from drake_vrb.mavlink.link_signing import LinkSigning
from drake_vrb.monitoring.log import json_safe
from drake_vrb.scenario import ScenarioError, load_scenario
from drake_vrb.simulation import run_simulation
from drake_vrb.vehicles.fence_upload import breach_reports
from drake_vrb.vehicles.flight_log import (
    link_statistics,
    log_arrays,
    socket_counters,
    telemetry_clearances,
    tracking_errors,
)
from drake_vrb.vehicles.ground_link import SwarmLink
from drake_vrb.vehicles.mavlink_swarm import ON_LOSS, MavlinkSwarm
from drake_vrb.vehicles.session import Session, SessionError, SessionSettings

DEFAULT_VEHICLES = "udpin:127.0.0.1:14540-14549"
OUTBOUND_STEPS = ("discover", "preflight", "fence", "assign", "arm", "takeoff", "offboard", "to_slots")
logger = logging.getLogger("drake_vrb.fly")


def add_arguments(parser):
    parser.add_argument("scenario", help="scenario YAML (e.g. diagrams/paper_exp1_five_quads.yaml)")
    parser.add_argument("--vehicles", default=DEFAULT_VEHICLES,
                        help=f"vehicle endpoints (default {DEFAULT_VEHICLES}: PX4 SITL / drake-vrb vehicles)")
    parser.add_argument("--input", choices=INPUTS, default=None,
                        help="live operator input as in drake-vrb teleop (default: the scenario's script)")
    parser.add_argument("--mavlink-endpoint", default="udpin:127.0.0.1:14551",
                        help="with --input mavlink: where MANUAL_CONTROL arrives (default udpin:127.0.0.1:14551)")
    parser.add_argument("--joystick-device", default="0", help="with --input joystick: index or name")
    parser.add_argument("--rate", type=float, default=50.0, help="targets per second per vehicle (default 50)")
    parser.add_argument("--duration", type=float, default=None,
                        help="seconds of VRB flight (default: the scenario's; with --input, until Ctrl-C)")
    parser.add_argument("--out", default=None, help="output directory (default out/fly_<scenario>)")
    parser.add_argument("--origin", default=None,
                        help="LAT,LON,ALT of the scenario's world origin (default: the home of the lowest system id)")
    parser.add_argument("--on-loss", choices=ON_LOSS, default="continue",
                        help="a vehicle is lost (no telemetry, or it left offboard control): fly on around "
                             "it (continue, default) or fly everyone home and land")
    parser.add_argument("--discover-timeout", type=float, default=10.0,
                        help="s to wait for the vehicles' heartbeats (default 10)")
    parser.add_argument("--signing-key", default=None,
                        help="MAVLink 2 signing key file (owner-only): sign what is sent, refuse unsigned input")
    parser.add_argument("--upload-fence", action=argparse.BooleanOptionalAction, default=None,
                        help="upload the scenario's flight volume as every vehicle's own geofence before arming "
                             "(default: when the volume has a fence zone or a ceiling)")
    parser.add_argument("--fence-action", choices=sorted(ACTIONS), default="hold",
                        help="what a vehicle does on a breach of its own fence: hold (PX4 Hold, ArduCopter Brake; "
                             "default), return, land or warn")


def run(args):
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        path = named_file(args.scenario)  # a shipped one is said before the vehicles take off
        scenario = load_scenario(path)
        endpoints = parse_udp_endpoints(args.vehicles)
        origin = parse_home(args.origin) if args.origin else None
        if not (math.isfinite(args.rate) and args.rate > 0):
            raise ValueError(f"--rate: expected a positive number of targets per second, got {args.rate}")
        if args.duration is not None and not args.duration > 0:
            raise ValueError(f"--duration: expected a positive number of seconds, got {args.duration}")
        upload = has_fence(scenario.world.volume) if args.upload_fence is None else args.upload_fence
        if upload and not has_fence(scenario.world.volume):
            raise ValueError(f"--upload-fence: {path} has no flight_volume fence zone or ceiling to upload")
        signing = LinkSigning.from_key_file(args.signing_key) if args.signing_key else None
        link = SwarmLink(endpoints, signing, telemetry_rate=max(args.rate, 20.0), rate=args.rate)
    except (ScenarioError, ValueError, OSError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    out_dir = pathlib.Path(args.out) if args.out else pathlib.Path("out") / f"fly_{path.stem}"
    out_dir.mkdir(parents=True, exist_ok=True)
    try:
        summary, ok = fly(scenario, link, args, out_dir, origin, upload)
    finally:
        link.close()
    (out_dir / "summary.json").write_text(json.dumps(json_safe(summary), indent=2, allow_nan=False) + "\n")
    print_fly_summary(summary)
    print(f"  wrote {out_dir / 'summary.json'} and {out_dir / 'link_log.npz'}")
    if not ok:
        print(f"error: {summary['session']['error']}", file=sys.stderr)
        return 1
    return 0


def print_fly_summary(summary):
    if "simulated_time" in summary:
        print(f"flew {summary['simulated_time']:.2f} s of the VRB with {summary['num_quads']} vehicles "
              f"({summary['real_time_factor']:.2f} vehicle s per wall s)"
              + (" -- interrupted" if summary["interrupted"] else ""))
        print(f"  from telemetry: min separation {summary['min_separation']:.3f} m, min obstacle clearance "
              f"{summary['min_obstacle_clearance']:.3f} m, collisions {summary['collisions']}, RMS tracking "
              f"error {summary['rms_tracking_error'] * 100:.1f} cm")
    telemetry = summary.get("telemetry", {})
    if telemetry.get("samples"):
        print(f"  whole session from telemetry: collisions {telemetry['collisions']}, min separation "
              f"{telemetry['min_separation']:.3f} m, min obstacle clearance "
              f"{telemetry['min_obstacle_clearance']:.3f} m")
    fence = summary.get("session", {}).get("fence") or {}
    if fence.get("uploaded"):
        print(f"  fence uploaded to every vehicle: {fence['zones']} ({fence['items']} items), action "
              f"{fence['action']}, parameters {next(iter(fence['parameters'].values()), {})}")
    for system_id, reported in fence.get("breaches", {}).items():
        print(f"  vehicle {system_id} reported of its fence: " + "; ".join(reported["texts"] or ["(FENCE_STATUS)"]))
    for step in summary.get("session", {}).get("steps", []):
        print(f"  {step['step']:<10} {'ok' if step['ok'] else 'FAILED'} {step['wall_time']:6.1f} s {step['message']}")


def fly(scenario, link, args, out_dir, origin, upload_fence=False):
    """The whole session; returns ``(summary, ok)``. Every path ends with the vehicles landed
    (or a message saying which could not)."""
    start = initial_plant_state(scenario)  # where the diagram's quads start: the slots, at rest
    settings = SessionSettings(discover_timeout=args.discover_timeout)
    session = Session(link, scenario.num_quads, start[:, :3], float(np.median(start[:, 5])), scenario.obstacles,
                      scenario.library.safety_diameter, scenario.params.radius, settings, world_reference=origin,
                      volume=scenario.world.volume, fence_action=args.fence_action if upload_fence else None)
    summary, error, interrupted = {}, None, False
    try:
        for name in OUTBOUND_STEPS:
            if name != "fence" or upload_fence:
                session.run_step(name, getattr(session, name))
        swarm = MavlinkSwarm(link, session.system_ids, period=1.0 / args.rate,
                             loss_timeout=settings.loss_timeout, on_loss=args.on_loss,
                             keep_out_radius=2 * scenario.params.radius + settings.margin)
        summary = fly_vrb(scenario, swarm, args, out_dir)
        interrupted = summary["interrupted"]
        error = summary["error"]
        for _, system_id, last, _, telemetry_lost in swarm.lost_log:
            if telemetry_lost:  # those that only left offboard control are still flown home
                session.mark_lost(system_id, last)
    except SessionError as failure:
        error = str(failure)
    except KeyboardInterrupt:
        interrupted = True
    except Exception as failure:  # noqa: BLE001 -- whatever went wrong, the vehicles come home first
        logger.exception("fly: unexpected error; flying the vehicles home")
        error = f"unexpected error: {failure!r}"
    landed = bring_home(session)
    if error is None and session.lost:
        error = f"vehicles {sorted(session.lost)} lost (no telemetry); they are left to their own failsafes"
    log = log_arrays(link)
    np.savez_compressed(out_dir / "link_log.npz", **log)
    vehicles = [i for i in session.system_ids if i in link.vehicles]
    report = session.report()
    uploaded = report["fence"]
    report["fence"] = {"uploaded": uploaded is not None, **(uploaded or {}), "breaches": breach_reports(link, vehicles)}
    summary.update({
        "session": {**report, "error": error or (None if landed else "not every vehicle landed"),
                    "interrupted": interrupted, "landed": landed, "on_loss": args.on_loss},
        "link": {"vehicles": link_statistics(link), "sockets": socket_counters(link), "rate": args.rate,
                 "keepalive_targets": link.keepalive_targets},
        "telemetry": telemetry_clearances(log, vehicles, scenario.obstacles, scenario.params.radius),
        "tracking": tracking_errors(log, vehicles),
    })
    return summary, error is None and landed


def fly_vrb(scenario, swarm, args, out_dir):
    """The VRB phase: the swarm diagram on the vehicles (``simulation.run_simulation``)."""
    meshcat, source = None, None
    if args.input:
        meshcat = Meshcat(MeshcatParams(host="127.0.0.1", port=0))
        print(f"drake-vrb fly: open {meshcat.web_url()} (Ctrl-C ends the flight and lands)", flush=True)
        source = make_source(args.input, scenario, meshcat=meshcat, joystick_device=args.joystick_device,
                             mavlink_endpoint=args.mavlink_endpoint)
    duration = args.duration if args.duration is not None else (math.inf if source else scenario.config.duration)
    try:
        # MavlinkSwarm paces the simulation by the vehicles' clock.
        summary = run_simulation(scenario, out_dir, meshcat=meshcat, realtime=False, duration=duration,
                                 operator_source=source, plant_override=swarm, progress=False)
    finally:
        if source is not None:
            source.close()
    return summary


def bring_home(session):
    """Fly back and land whatever flies; True if every vehicle that flew is on the ground."""
    try:
        if session.flying():
            try:
                session.run_step("return", session.return_home)
            except SessionError as error:
                logger.error("%s: landing where they are", error)
            session.run_step("land", session.land)
        session.disarm_grounded()
        return True
    except KeyboardInterrupt:
        logger.error("interrupted again: landing where they are")
        try:
            session.land()
        except SessionError as error:
            logger.error("%s", error)
        return False
    except SessionError:
        return False
