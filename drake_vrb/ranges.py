"""The allowed range of every number of a scenario: physical signs, and bounds beyond which a
value can only be a mistake (docs/scenarios.md lists them; ``scenario.load_scenario`` checks them
first, naming the key)."""

import dataclasses

from drake_vrb.math.checks import ANGLE_LIMIT, COORDINATE_LIMIT, MAX_QUADS, TIME_LIMIT

MIN_PERIOD = 1e-4  # s: no rate of this project runs faster (10 kHz; binary fractions down to 1/8192 s)
MAX_SPEED = 100.0  # m/s (and rad/s): a VRB commanded faster is a mistake
MAX_OBSTACLES = 1000  # every quad's distance to every cylinder is computed at each log sample


@dataclasses.dataclass(frozen=True)
class Range:
    """An allowed interval ``[low, high]`` (``(low, high]`` when ``open_low``) in ``unit``."""

    low: float
    high: float
    unit: str = ""
    open_low: bool = False

    def __str__(self):
        text = f"{'(' if self.open_low else '['}{self.low:g}, {self.high:g}]"
        return f"{text} {self.unit}".rstrip()

    def contains(self, value):
        return (self.low < value if self.open_low else self.low <= value) and value <= self.high


def _positive(high, unit=""):
    return Range(0.0, high, unit, open_low=True)


_LENGTH, _GAIN, _RATE = _positive(1e3, "m"), Range(0.0, 1e3, "m/s"), _positive(1e3, "1/s")
# Scenario key -> allowed range. ``[]`` is every entry of a list, ``.0`` its first number.
RANGES = {
    "num_quads": Range(1, MAX_QUADS, "(and as many as the formation file has)"),
    "transformation_duration": Range(0.0, TIME_LIMIT, "s (0 = the library's)"),
    "max_tracking_error": Range(0.0, 1e3, "m (0 = the library's safety diameter)"),
    "formation_scale": Range(0.0, 100.0, "(0 = as the tracking tube needs)"),
    "duration": _positive(TIME_LIMIT, "s"),
    "quadrotor.overrides.mass": Range(1e-4, 1e4, "kg"),
    "quadrotor.overrides.arm_length": Range(1e-3, 100.0, "m"),
    "quadrotor.overrides.force_constant": _positive(1e6, "N per unit input"),
    "quadrotor.overrides.moment_constant": _positive(1e6, "N m per unit input"),
    "quadrotor.overrides.max_rotor_thrust": _positive(1e9, "(and above hover)"),
    "quadrotor.overrides.gravity": _positive(100.0, "m/s^2"),
    "quadrotor.inertia_diagonal[]": _positive(1e6, "kg m^2"),
    "initial_vrb.position[]": Range(-COORDINATE_LIMIT, COORDINATE_LIMIT, "m"),
    "initial_vrb.yaw": Range(-ANGLE_LIMIT, ANGLE_LIMIT, "rad"),
    "obstacles[].center[]": Range(-COORDINATE_LIMIT, COORDINATE_LIMIT, "m"),
    "obstacles[].radius": Range(0.0, COORDINATE_LIMIT, "m"),
    "obstacles[].length": Range(0.0, COORDINATE_LIMIT, "m"),
    "obstacles[].scale": _positive(1e6),
    "flight_volume.ground_height": Range(-COORDINATE_LIMIT, COORDINATE_LIMIT, "m"),
    "flight_volume.ceiling": Range(-COORDINATE_LIMIT, COORDINATE_LIMIT, "m (0 = no ceiling)"),
    "flight_volume.margin": Range(0.0, 1e3, "m"),
    "flight_volume.inclusion.polygon[].0": Range(-COORDINATE_LIMIT, COORDINATE_LIMIT, "m"),
    "flight_volume.inclusion.center[]": Range(-COORDINATE_LIMIT, COORDINATE_LIMIT, "m"),
    "flight_volume.inclusion.radius": Range(0.0, COORDINATE_LIMIT, "m"),
    "flight_volume.exclusions[].polygon[].0": Range(-COORDINATE_LIMIT, COORDINATE_LIMIT, "m"),
    "flight_volume.exclusions[].center[]": Range(-COORDINATE_LIMIT, COORDINATE_LIMIT, "m"),
    "flight_volume.exclusions[].radius": Range(0.0, COORDINATE_LIMIT, "m"),
    "obstacles[].position[]": Range(-COORDINATE_LIMIT, COORDINATE_LIMIT, "m"),
    "obstacles[].rpy[]": Range(-ANGLE_LIMIT, ANGLE_LIMIT, "rad"),
    "obstacles[].axis[]": Range(-COORDINATE_LIMIT, COORDINATE_LIMIT),
    "obstacles[].normal[]": Range(-COORDINATE_LIMIT, COORDINATE_LIMIT),
    "obstacles[].size[]": Range(0.0, COORDINATE_LIMIT, "m"),
    "obstacles[].points[].0": Range(-COORDINATE_LIMIT, COORDINATE_LIMIT, "m"),
    "obstacles[].motion.keyframes[].time": Range(-TIME_LIMIT, TIME_LIMIT, "s"),
    "obstacles[].motion.keyframes[].position[]": Range(-COORDINATE_LIMIT, COORDINATE_LIMIT, "m"),
    "obstacles[].motion.keyframes[].rpy[]": Range(-ANGLE_LIMIT, ANGLE_LIMIT, "rad"),
    "obstacles[].motion.live.origin[]": Range(-COORDINATE_LIMIT, COORDINATE_LIMIT, "deg, deg, m"),
    "obstacles[].motion.live.system_id": Range(0, 255),
    "obstacles[].motion.live.timeout": Range(0.0, TIME_LIMIT, "s"),
    "obstacles[].motion.max_speed": Range(0.0, MAX_SPEED, "m/s"),
    "obstacles[].motion.max_acceleration": Range(0.0, 1e3, "m/s^2"),
    "operator.joystick[].0": Range(-TIME_LIMIT, TIME_LIMIT, "s"),
    "operator.formation_requests[].time": Range(-TIME_LIMIT, TIME_LIMIT, "s"),
    "operator.keyframes[].time": Range(-TIME_LIMIT, TIME_LIMIT, "s"),
    "operator.keyframes[].position[]": Range(-COORDINATE_LIMIT, COORDINATE_LIMIT, "m"),
    "operator.keyframes[].euler[]": Range(-ANGLE_LIMIT, ANGLE_LIMIT, "rad"),
    "operator.formation_buttons[]": Range(0, 255),
    "rates.controller": Range(MIN_PERIOD, 1.0, "s (and stable)"),
    "rates.planning": Range(MIN_PERIOD, 0.25, "s"),
    "visualization.period": Range(MIN_PERIOD, TIME_LIMIT, "s"),
    "visualization.full_geometry_max": Range(0, MAX_QUADS),
    "visualization.highlight[]": Range(0, MAX_QUADS - 1, "(and a quad of the swarm)"),
    "visualization.highlight_count": Range(0, MAX_QUADS),
    "visualization.shape_tolerance": Range(0.0, 1e3, "m (0 = automatic)"),
    "visualization.live_messages_per_s": Range(40.0, 1e6, "(above the 40 reserved)", open_low=True),
    "visualization.live_mb_per_s": _positive(1e4, "MB/s"),
    "visualization.replay_mb_per_s": _positive(1e4, "MB per simulated s"),
    "visualization.low_margin": Range(0.0, 1e3, "m"),
    "log.period": Range(0.0, TIME_LIMIT, "s (0 = chosen by swarm size)"),
    "joystick.time_constant": Range(1e-3, 100.0, "s"),
    "vrb_dynamics.e1": Range(0.0, 1e3, "m/s^2"),
    "vrb_dynamics.e2": Range(0.0, 1e3, "m/s^2"),
    "vrb_dynamics.e3": Range(0.0, 1e3, "rad/s^2"),
    "vrb_dynamics.a": _RATE,
    "vrb_dynamics.alpha": _RATE,
    "vrb_dynamics.obstacle_field.gain": _GAIN,
    "vrb_dynamics.obstacle_field.sigma_along": _LENGTH,
    "vrb_dynamics.obstacle_field.sigma_across": _LENGTH,
    "vrb_dynamics.obstacle_field.still_speed": _positive(MAX_SPEED, "m/s"),
    "fields.formation_gain": _RATE,
    "fields.smoothing_rate": _RATE,
    "fields.obstacle_gain": _GAIN,
    "fields.obstacle_sigma": _LENGTH,
    "fields.obstacle_clearance": Range(0.0, 1e3, "m"),
    "fields.obstacle_cutoff": _positive(COORDINATE_LIMIT, "m"),
    "fields.obstacle_swirl": Range(0.0, 100.0),
    "fields.obstacle_parting_width": _LENGTH,
    "fields.swarm_gain": _GAIN,
    "fields.swarm_sigma": _LENGTH,
    "fields.swarm_clearance": Range(0.0, 1e3, "m"),
    "fields.swarm_cutoff": _LENGTH,
    "fields.boundary_cutoff": _LENGTH,
    "safety.obstacle_margin": _LENGTH,
    "safety.downwash_ratio": Range(1.0, 100.0),
    "safety.brake_rate": _RATE,
    "safety.rejoin_rate": _RATE,
    "safety.rejoin_error": _LENGTH,
    "safety.rejoin_speed": _positive(MAX_SPEED, "m/s"),
    "safety.slow_onset": Range(0.0, 1e3, "m"),
    "safety.slow_distance": _LENGTH,
    "safety.max_tilt": Range(0.0, 80.0, "deg (below 80)", open_low=True),
    "safety.thrust_use": Range(0.0, 1.0, "(below 1)", open_low=True),
    "safety.descent": Range(0.0, 1.0, "(below 1)", open_low=True),
    "safety.mover_horizon": Range(0.0, 100.0, "s (0 = 10 / brake_rate)"),
    "faults[].quad": Range(0, MAX_QUADS - 1, "(and a quad of the swarm)"),
    "faults[].time": Range(0.0, TIME_LIMIT, "s (and within the run)"),
    "faults[].rotors[]": Range(0, 3),
    "faults[].termination_delay": Range(0.0, TIME_LIMIT, "s"),
    "faults[].duration": Range(0.0, TIME_LIMIT, "s"),
    "faults[].drift_speed": Range(0.0, MAX_SPEED, "m/s"),
    "faults[].drift_direction[]": Range(-COORDINATE_LIMIT, COORDINATE_LIMIT),
    "fault_detection.error": Range(0.0, 1e3, "m (0 = 0.5 m or what the tracking tube lets an estimate trail)"),
    "fault_detection.velocity_error": _positive(1e3, "m/s"),
    "fault_detection.time": _positive(TIME_LIMIT, "s"),
    "fault_detection.acceleration_error": _positive(1e3, "m/s^2"),
    "fault_detection.keep_outs": Range(0, 10000, "(0 = one per scheduled fault, at least 2)"),
    "controller.kp[]": _positive(1e6, "1/s^2"),
    "controller.kv[]": _positive(1e6, "1/s"),
    "controller.kR[]": _positive(1e6, "1/s^2"),
    "controller.kw[]": _positive(1e6, "1/s"),
    "environment.seed": Range(0, 1e9),
    "environment.wind.mean[]": Range(-MAX_SPEED, MAX_SPEED, "m/s"),
    "environment.wind.turbulence[]": Range(0.0, 50.0, "m/s"),
    "environment.wind.altitude": Range(0.0, COORDINATE_LIMIT, "m (0 = the initial VRB altitude)"),
    "environment.wind.length_scales[]": _positive(COORDINATE_LIMIT, "m"),
    "environment.wind.modes": Range(1, 4096),
    "environment.wind.period": _positive(1.0, "s"),
    "environment.aerodynamics.parasitic_drag[]": Range(0.0, 10.0, "N/(m/s)^2"),
    "environment.aerodynamics.rotor_drag": Range(0.0, 1.0, "N/(rad/s m/s)"),
    "environment.aerodynamics.inflow": Range(0.0, 1.0, "N/(rad/s m/s)"),
    "environment.aerodynamics.translational_lift": Range(0.0, 10.0, "N/(m/s)^2"),
    "environment.aerodynamics.flapping": Range(0.0, 1.0, "N m/(rad/s m/s)"),
    "environment.motors.thrust_coefficient": _positive(1.0, "N/(rad/s)^2"),
    "environment.motors.time_constant": Range(0.0, 10.0, "s"),
    "environment.motors.min_speed": Range(0.0, 1e5, "rad/s"),
    "environment.motors.max_speed": Range(0.0, 1e5, "rad/s (0 = no limit)"),
    "environment.motors.noise": Range(0.0, 1e4, "rad/s"),
    **{f"environment.model_error.{name}_bias": Range(-0.5, 1.0, "(relative)", open_low=True)
       for name in ("mass", "inertia", "thrust", "torque")},
    **{f"environment.model_error.{name}_spread": Range(0.0, 0.5, "(relative)")
       for name in ("mass", "inertia", "thrust", "torque")},
    "environment.sensing.position.period": Range(0.0, 10.0, "s"),
    "environment.sensing.position.latency": Range(0.0, 10.0, "s"),
    "environment.sensing.position.noise[]": Range(0.0, 100.0, "m"),
    "environment.sensing.position.drift[]": Range(0.0, 100.0, "m"),
    "environment.sensing.position.common_drift[]": Range(0.0, 100.0, "m"),
    "environment.sensing.position.drift_time": _positive(TIME_LIMIT, "s"),
    "environment.sensing.onboard.latency": Range(0.0, 10.0, "s"),
    "environment.sensing.onboard.velocity_noise[]": Range(0.0, 100.0, "m/s"),
    "environment.sensing.onboard.attitude_noise[]": Range(0.0, 1.0, "rad"),
    "environment.sensing.onboard.rate_noise[]": Range(0.0, 100.0, "rad/s"),
    "environment.downwash.rotor_radius": Range(0.0, 100.0, "m (0 = half the arm length)"),
    "environment.downwash.depth": Range(0.0, 1e3, "m (0 = 20 arm lengths)"),
    "environment.downwash.jet_constant": _positive(100.0),
    "environment.downwash.spreading_rate": _positive(1.0),
    "environment.downwash.air_density": _positive(100.0, "kg/m^3"),
    "environment.disturbance.peak[]": Range(0.0, 100.0, "m/s^2"),
    "environment.disturbance.mean[]": Range(0.0, 100.0, "m/s^2"),
}


def values_at(config, path):
    """``(key, value)`` of every value of ``config`` at the :data:`RANGES` path ``path``, with
    list indices filled in (``obstacles[2].radius``); absent dictionary keys give nothing."""
    def walk(node, parts, key):
        if not parts:
            yield key, node
            return
        part, rest = parts[0], parts[1:]
        each = part.endswith("[]")
        name = part[:-2] if each else part
        if name.isdigit():
            child, key = node[int(name)], f"{key}[{name}]"
        elif isinstance(node, dict):
            if name not in node:
                return
            child, key = node[name], f"{key}.{name}"
        else:
            child, key = getattr(node, name), f"{key}.{name}" if key else name
        if each:
            for i, item in enumerate(child or ()):  # an unset optional list has no entries
                yield from walk(item, rest, f"{key}[{i}]")
        else:
            yield from walk(child, rest, key)
    yield from walk(config, path.split("."), "")


def check_ranges(config):
    """ValueError for the first value outside its :data:`RANGES` interval (or more than
    :data:`MAX_OBSTACLES` obstacles)."""
    if len(config.obstacles) > MAX_OBSTACLES:
        raise ValueError(f"obstacles: at most {MAX_OBSTACLES} cylinders, got {len(config.obstacles)}")
    for path, allowed in RANGES.items():
        for key, value in values_at(config, path):
            if value is not None and not allowed.contains(value):
                raise ValueError(f"{key}: expected a value in {allowed}, got {value!r}")
