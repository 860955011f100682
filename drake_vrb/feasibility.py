"""Is a scenario sound before it is flown? Every number within a stated range, and a flight the
quadrotors can physically follow.

``load_scenario`` calls :func:`drake_vrb.ranges.check_ranges` (every number within its range)
and then :func:`check_flight`; each problem is a ``ValueError`` whose message starts with the
scenario key. Two kinds of checks:

* **Slots**: the formations' safety diameter must be at least two quad radii, and the quads
  as far apart as the safety layer's tracking tube needs (:func:`fit_formations` scales them).
* **Flight envelope** (``quadrotor.limits``): the control period must keep the sampled hover
  loop stable for the scenario's quadrotor and gains; the teleoperated VRB's top speed and the
  peak accelerations of its stick response (stick filter, velocity pole a, smoothing poles
  alpha, yaw spinning the outermost slot), of a keyframed VRB (minimum snap, evaluated at the
  formations' outermost slots) and of the transformations (a lower bound: some quad must
  travel the directed Hausdorff distance between the formations along the degree-9
  smoothstep) must be within what the rotors can produce.
"""

import dataclasses
import functools
import math

import numpy as np
from scipy import signal
from scipy.spatial import cKDTree

from drake_vrb.formations.transformation import SMOOTHSTEP
from drake_vrb.quadrotor.limits import control_period_is_stable, flight_envelope, max_stable_control_period
from drake_vrb.quadrotor.se3 import ControllerGains
from drake_vrb.ranges import MAX_SPEED
from drake_vrb.vrb.kinematics import flat_outputs
from drake_vrb.vrb.min_snap import min_snap_vrb

KEYFRAME_SAMPLES = 64  # per keyframe segment, to find peak accelerations


# ---- the flight envelope ---------------------------------------------------------------------

@functools.lru_cache(maxsize=64)
def _period_check(period, params, gains):
    gains = ControllerGains(*map(list, gains))
    if control_period_is_stable(period, params, gains):
        return None
    return max_stable_control_period(params, gains, upper=period)


def check_control_period(period, params, gains):
    """ValueError unless the hover loop sampled every ``period`` s is stable."""
    key = tuple(tuple(getattr(gains, name)) for name in ("kp", "kv", "kR", "kw"))
    limit = _period_check(float(period), params, key)
    if limit is not None:
        raise ValueError(f"rates.controller: the sampled hover loop of this quadrotor and these controller "
                         f"gains is unstable at {period:g} s; the longest stable control period is about "
                         f"{limit:.3g} s (use a binary fraction below it, e.g. 1/128)")


@functools.lru_cache(maxsize=64)
def stick_step_response(time_constant, a, alpha):
    """``(times, response)``: the VRB chain's response to a unit step of the commanded velocity
    through the stick filter, ``1/(tau s + 1) a/(s + a) (alpha/(s + alpha))^3`` (vrb.sources);
    ``response[k]`` is the k-th derivative of the velocity (k = 0..3) per unit of top speed."""
    denominator = np.polymul(np.polymul([time_constant, 1.0], [1.0, a]), np.polymul(
        np.polymul([1.0, alpha], [1.0, alpha]), [1.0, alpha]))
    gain = a * alpha ** 3
    times = np.linspace(0.0, 12.0 * max(time_constant, 1.0 / a, 1.0 / alpha), 6000)
    response = []
    for order in range(4):
        numerator = np.zeros(order + 1)
        numerator[0] = gain
        response.append(signal.step(signal.lti(numerator, denominator), T=times)[1])
    return times, np.array(response)


def stick_step_peaks(time_constant, a, alpha):
    """Peaks of the velocity's derivatives 1, 2, 3 in :func:`stick_step_response`."""
    return tuple(float(np.max(np.abs(r))) for r in stick_step_response(time_constant, a, alpha)[1][1:])


def outermost_slots(library):
    """``(P, 3)`` slots of every formation that are extreme along the axes and in distance from
    the VRB origin: where a rotating VRB asks for the largest accelerations."""
    points = []
    for formation in library:
        p = formation.positions
        points.append(p[[np.argmax(np.linalg.norm(p, axis=1)), *np.argmax(p, axis=0), *np.argmin(p, axis=0)]])
    return np.unique(np.concatenate(points), axis=0)


def _envelope_error(key, what, acceleration, envelope, advice):
    excess = float(np.max(envelope.excess(acceleration)))
    if excess > 0:
        peak = float(np.max(np.linalg.norm(acceleration, axis=-1)))
        raise ValueError(
            f"{key}: {what} asks for accelerations up to {peak:.4g} m/s^2, beyond what the quadrotors can "
            f"produce (thrust/weight {envelope.thrust_acceleration / envelope.gravity:.3g}: at most "
            f"{envelope.max_horizontal_acceleration:.3g} m/s^2 horizontally, {envelope.max_climb_acceleration:.3g} "
            f"m/s^2 up, {envelope.gravity:.3g} m/s^2 down); {advice}")


def stick_demands(vrb, time_constant, radius, e1, e2, e3):
    """``(demands (2, 3), spin)``: the peak slot accelerations (world, m/s^2; climbing and
    descending) of a full stick step with VRB gains ``e1, e2, e3`` (the other settings of
    ``vrb``), and the part of the horizontal one that spinning a slot at ``radius`` m takes."""
    speed = math.sqrt(2.0) * e1 / vrb.a + vrb.obstacle_field.gain
    climb, yaw_rate = e2 / vrb.a, e3 / vrb.a
    _, (unit_rate, unit_acceleration, *_) = stick_step_response(time_constant, vrb.a, vrb.alpha)
    # Sticks move independently: the worst translation peak plus the worst spin of the slot
    # (tangential r w' and centripetal r w^2 at the same instant).
    spin = radius * np.max(np.hypot(yaw_rate * unit_acceleration, (yaw_rate * unit_rate) ** 2))
    horizontal = speed * np.max(np.abs(unit_acceleration)) + spin
    vertical = climb * np.max(np.abs(unit_acceleration))
    return np.array([[horizontal, 0.0, vertical], [horizontal, 0.0, -vertical]]), float(spin)


def round_down(x):
    """``x`` >= 0 rounded down to 3 significant digits (a suggested value that still fits)."""
    if x <= 0.0:
        return 0.0
    step = 10.0 ** (math.floor(math.log10(x)) - 2)
    return math.floor(x / step * (1.0 + 1e-12)) * step


def largest_fitting(fits, high):
    """The largest ``x`` in ``[0, high]`` with ``fits(x)`` (``fits`` monotone: true below some
    value), rounded down to 3 significant digits; None if not even 0 fits."""
    if not fits(0.0):
        return None
    low = 0.0
    for _ in range(60):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if fits(middle) else (low, middle)
    return round_down(low)


def stick_advice(vrb, time_constant, radius, envelope):
    """What to change when a full stick asks too much: the largest e1, e2 and e3 that fit, each
    with the other two as set, and all three scaled by one factor (computed by bisection on the
    check itself; each demand grows with each gain, so every smaller value fits too)."""
    gains = {"e1": vrb.e1, "e2": vrb.e2, "e3": vrb.e3}

    def fits(values):
        demands, _ = stick_demands(vrb, time_constant, radius, values["e1"], values["e2"], values["e3"])
        return float(np.max(envelope.excess(demands))) <= 0.0

    alone = [f"{key} <= {value:.3g}" for key in gains
             if (value := largest_fitting(lambda x, key=key: fits({**gains, key: x}), gains[key])) is not None]
    scale = largest_fitting(lambda f: fits({key: f * value for key, value in gains.items()}), 1.0)
    scaled = {key: round_down(scale * value) for key, value in gains.items()}
    advice = (f"it fits with {', or '.join(alone)} (the others as set), or " if alone else "it fits with ")
    advice += f"all three scaled by {scale:.3g}: " + ", ".join(f"{k}: {v:.3g}" for k, v in scaled.items())
    if scaled["e1"] / vrb.a <= vrb.obstacle_field.gain:
        advice += f" (and vrb_dynamics.obstacle_field.gain below e1/a = {scaled['e1'] / vrb.a:.3g} m/s)"
    return advice + "; or lower the poles a and alpha"


def check_teleop_dynamics(config, envelope, radius):
    """The teleoperated VRB's top speeds and the peak slot accelerations of a full stick step
    (horizontal sticks on the diagonal, yaw spinning a slot at ``radius`` m)."""
    vrb = config.vrb_dynamics
    speed = math.sqrt(2.0) * vrb.e1 / vrb.a + vrb.obstacle_field.gain
    climb, yaw_rate = vrb.e2 / vrb.a, vrb.e3 / vrb.a
    tops = (("e1", "speed sqrt(2) e1/a + V1 gain (diagonal stick)", speed, "m/s"),
            ("e2", "climb rate e2/a", climb, "m/s"), ("e3", "yaw rate e3/a", yaw_rate, "rad/s"))
    for name, what, value, unit in tops:
        if value > MAX_SPEED:
            raise ValueError(f"vrb_dynamics.{name}: the top {what} = {value:.4g} {unit} exceeds {MAX_SPEED:g} {unit}")
    if vrb.e1 > 0 and vrb.obstacle_field.gain >= vrb.e1 / vrb.a:
        raise ValueError(f"vrb_dynamics.obstacle_field.gain: {vrb.obstacle_field.gain} m/s must be below the top "
                         f"stick speed e1/a = {vrb.e1 / vrb.a:.4g} m/s so that the operator can overcome V1")
    time_constant = config.joystick.time_constant
    demands, spin = stick_demands(vrb, time_constant, radius, vrb.e1, vrb.e2, vrb.e3)
    if float(np.max(envelope.excess(demands))) > 0:
        _envelope_error("vrb_dynamics", f"a full stick (top speed {speed:.3g} m/s, climb {climb:.3g} m/s, yaw "
                        f"{yaw_rate:.3g} rad/s at {radius:.3g} m from the VRB origin, which alone takes "
                        f"{spin:.3g} m/s^2)", demands, envelope, stick_advice(vrb, time_constant, radius, envelope))


def check_keyframes(frames, envelope, slots):
    """Peak accelerations of the keyframed VRB (minimum snap) at the outermost ``slots``."""
    times = np.array([frame.time for frame in frames])
    trajectory = min_snap_vrb(times, [frame.position for frame in frames], [frame.euler for frame in frames])
    local = np.zeros((len(slots), 5, 3))
    local[:, 0] = slots
    for k in range(len(frames) - 1):
        samples = np.linspace(times[k], times[k + 1], KEYFRAME_SAMPLES)
        jets = [trajectory.jet(t) for t in samples]
        if not np.all(np.isfinite(jets)):
            raise ValueError(f"operator.keyframes[{k}]: the minimum-snap trajectory to keyframes[{k + 1}] is not "
                             f"finite (keyframes {times[k + 1] - times[k]:g} s apart: too close together?)")
        acceleration = np.stack([flat_outputs(jet, local)[:, 2, :3] for jet in jets])
        excess = envelope.excess(acceleration).max(axis=1)
        if excess.max() > 0:
            worst = int(np.argmax(excess))
            _envelope_error(f"operator.keyframes[{k}]", f"the motion to keyframes[{k + 1}] "
                            f"({times[k + 1] - times[k]:g} s later; worst at t = {samples[worst]:.4g} s)",
                            acceleration[worst], envelope, "give these keyframes more time or bring them closer")


SMOOTHSTEP_PEAK_ACCELERATION = float(np.max(np.abs(np.polynomial.polynomial.polyval(
    np.linspace(0.0, 1.0, 20001), np.polynomial.polynomial.polyder(SMOOTHSTEP, 2)))))


SMOOTHSTEP_PEAK_SPEED = float(np.polynomial.polynomial.polyval(0.5, np.polynomial.polynomial.polyder(SMOOTHSTEP)))


def farthest_moves(library):
    """For every ordered pair of formations of ``library``, a lower bound of the longest path of
    its transformation: ``(distance (m), start name, target name, unit direction)``, the
    directed Hausdorff distance (some target slot is that far from every start slot)."""
    trees = [cKDTree(formation.positions) for formation in library]
    for a, start in enumerate(library):
        for b, target in enumerate(library):
            if a == b:
                continue
            distance, index = trees[a].query(target.positions)
            j = int(np.argmax(distance))
            if distance[j] > 0:
                direction = (target.positions[j] - start.positions[index[j]]) / distance[j]
                yield float(distance[j]), start.name, target.name, direction


def check_transformations(library, duration, envelope):
    """Every transformation of ``library`` at ``duration`` s: some quad must travel at least the
    directed Hausdorff distance from the start formation to the target one, with the peak
    acceleration of the degree-9 smoothstep (``SMOOTHSTEP_PEAK_ACCELERATION d / T^2``)."""
    worst = None  # (shortest duration that fits, pair, distance, direction)
    for distance, a, b, direction in farthest_moves(library):
        shortest = math.sqrt(SMOOTHSTEP_PEAK_ACCELERATION * distance / envelope.max_along(direction))
        if worst is None or shortest > worst[0]:
            worst = (shortest, (a, b), distance, direction)
    if worst is not None and worst[0] > duration:
        shortest, (a, b), distance, direction = worst
        peak = SMOOTHSTEP_PEAK_ACCELERATION * distance / duration ** 2
        _envelope_error("transformation_duration", f"{duration:g} s for {a} -> {b} (a quad travels at least "
                        f"{distance:.3g} m)", np.array([peak * direction, -peak * direction]), envelope,
                        f"use at least {shortest:.3g} s")


def safety_notes(config, params, library):
    """Notes on a flight the safety layer will hold back: a transformation whose quads move
    faster (at least at the peak of the smoothstep over the directed Hausdorff distance) than
    the brake can stop from inside the acceleration box. Those quads are braked, fall behind
    their slots and re-join; the flight stays safe but not as planned."""
    if not config.safety.enabled or len(library) < 2:
        return []
    limit = config.safety.certifiable_speed(params)
    duration = config.transformation_duration or library.transformation_duration
    distance, a, b, _ = max(farthest_moves(library), key=lambda move: move[0], default=(0.0, "", "", None))
    peak = SMOOTHSTEP_PEAK_SPEED * distance / duration
    if peak <= limit:
        return []
    return [f"transformations: {a} -> {b} moves a quad at {peak:.3g} m/s or more ({distance:.3g} m in "
            f"{duration:g} s), faster than the safety layer brakes from inside its acceleration box "
            f"({limit:.3g} m/s at safety.brake_rate {config.safety.brake_rate:g}): such quads are held back. "
            f"Use transformation_duration >= {SMOOTHSTEP_PEAK_SPEED * distance / limit:.3g} s or "
            f"safety.brake_rate <= {config.safety.brake_rate * limit / peak:.3g}"]


def check_flight(config, params, library):
    """The flight-envelope checks of the module docstring for a ``Scenario`` ``config`` (whose
    ranges :func:`drake_vrb.ranges.check_ranges` accepted) with its ``QuadrotorParams`` and ``FormationLibrary``;
    ValueError naming the key."""
    if library.safety_diameter < 2.0 * params.radius:
        raise ValueError(f"formations: the safety diameter {library.safety_diameter:g} m of {library.source} is "
                         f"less than two quad radii ({2.0 * params.radius:g} m: 1.5 arm lengths each), so quads "
                         f"in neighbouring slots would touch; use a larger safety diameter or a smaller quadrotor")
    envelope = flight_envelope(params)
    check_control_period(config.rates.controller, params, config.controller)
    slots = outermost_slots(library)
    if config.operator.keyframes:
        check_keyframes(config.operator.keyframes, envelope, slots)
    else:
        check_teleop_dynamics(config, envelope, float(np.max(np.linalg.norm(slots[:, :2], axis=1))))
    if len(library) > 1:
        check_transformations(library, config.transformation_duration or library.transformation_duration, envelope)


def fit_formations(config, library, tube, notes):
    """``(library, scale)``: the formation library as large as the tracking ``tube`` needs
    (``formation_scale``), and ``config.fields.boundary_cutoff`` beyond the tube's margin, each
    change noted in ``notes``; ValueError naming the key when a set scale leaves the quads too
    close."""
    diameter = min(formation.safety_diameter for formation in library)
    needed = tube.separation / diameter if config.safety.enabled and config.safety.tube else 1.0
    scale = config.formation_scale or max(1.0, needed)
    if scale < needed * (1.0 - 1e-9):
        raise ValueError(f"formation_scale: {scale:g} keeps the quads {scale * diameter:.3g} m apart; the tracking "
                         f"tube of this environment needs {tube.separation:.3g} m ({tube.describe()}): use "
                         f"formation_scale >= {needed:.3g}, 0 (as the tube needs), or safety.tube: false")
    widened = config.safety.enabled and config.safety.tube and tube.obstacle > config.safety.obstacle_margin
    if widened and config.fields.boundary_cutoff <= tube.margin:
        cutoff = math.ceil((tube.margin + 0.2) * 10.0) / 10.0
        notes.append(f"fields.boundary_cutoff: raised from {config.fields.boundary_cutoff:g} to {cutoff:g} m, so that "
                     f"the VRB keeps its slots beyond the tracking tube's margin ({tube.margin:.3g} m) from the ground "
                     f"and the flight volume's boundaries")
        config.fields = dataclasses.replace(config.fields, boundary_cutoff=cutoff)
    if scale == 1.0:
        return library, 1.0
    if not config.formation_scale:
        notes.append(f"formations: scaled by {scale:.3g} to {scale * diameter:.3g} m between quads, as the "
                     f"{config.environment.preset} environment's {tube.describe()} needs (formation_scale)")
    return library.scaled(scale), scale
