"""The scenario key ``environment``: a preset (``environment.presets``) and any figure over it.

Every figure is optional in a scenario file (``null`` or absent: the preset's);
:func:`resolve_environment` fills them in from the preset, checks them and returns the
environment of a run, which says what the plant, the diagram and the vehicles add
(:func:`plant_model`, :func:`sensor_channels`, :func:`turbulence_field`, :func:`wake_model`).
Under ``ideal`` nothing is added. Every random draw -- the quads' model errors, the gust field,
the seeds of the noise sources -- comes from ``environment.seed``, so a seed reproduces a run.
"""

import dataclasses
import math
import typing

import numpy as np

from drake_vrb.environment.downwash import WakeModel
from drake_vrb.environment.presets import preset_figures
from drake_vrb.environment.sensing import ONBOARD_COMPONENTS, POSITION_COMPONENTS, Channel
from drake_vrb.environment.wind import TurbulenceField, mil_length_scales
from drake_vrb.math.layouts import ROTOR_COUNT
from drake_vrb.quadrotor.aerodynamics import Aerodynamics, Motors
from drake_vrb.quadrotor.plant_model import PlantModel

MAX_MODES = 4096


@dataclasses.dataclass
class WindConfig:
    """Constant wind plus Dryden turbulence (``environment.wind``)."""

    mean: list[float] | None = None  # m/s, world [x, y, z]
    turbulence: list[float] | None = None  # m/s, sigma of [u, v, w] (along, across the mean wind, up)
    altitude: float | None = None  # m, for MIL-F-8785C's length scales; 0: the initial VRB altitude
    length_scales: list[float] | None = None  # m, [L_u, L_v, L_w]; []: MIL-F-8785C's at the altitude
    modes: int | None = None  # Fourier modes per distinct length scale
    period: float | None = None  # s between samples of the wind at the quads


@dataclasses.dataclass
class AerodynamicsConfig:
    """RotorPy's coefficients (``quadrotor.aerodynamics.Aerodynamics``)."""

    parasitic_drag: list[float] | None = None
    rotor_drag: float | None = None
    inflow: float | None = None
    translational_lift: float | None = None
    flapping: float | None = None


@dataclasses.dataclass
class MotorsConfig:
    """The motors (``quadrotor.aerodynamics.Motors``); ``max_speed`` 0: no limit."""

    thrust_coefficient: float | None = None
    time_constant: float | None = None
    min_speed: float | None = None
    max_speed: float | None = None
    noise: float | None = None


@dataclasses.dataclass
class ModelErrorConfig:
    """Relative errors of the true quads against the controller's model: a bias common to all
    quads plus a per-quad (per-rotor for thrust and torque) uniform spread of +-spread."""

    mass_bias: float | None = None
    mass_spread: float | None = None
    inertia_bias: float | None = None
    inertia_spread: float | None = None
    thrust_bias: float | None = None
    thrust_spread: float | None = None
    torque_bias: float | None = None
    torque_spread: float | None = None


@dataclasses.dataclass
class PositionSensingConfig:
    """The position fix (``environment.sensing``)."""

    period: float | None = None  # s between fixes; at most the control period: every tick
    latency: float | None = None  # s from a fix to its use
    noise: list[float] | None = None  # m, white, per fix
    drift: list[float] | None = None  # m, Gauss-Markov, each quad's own
    common_drift: list[float] | None = None  # m, Gauss-Markov, one shared by every quad
    drift_time: float | None = None  # s
    predicted: bool | None = None  # estimate = true position + the fix's error (else the fix)


@dataclasses.dataclass
class OnboardSensingConfig:
    """The onboard estimate of velocity, attitude and Euler-angle rates, every control tick."""

    latency: float | None = None
    velocity_noise: list[float] | None = None  # m/s
    attitude_noise: list[float] | None = None  # rad (roll, pitch, yaw)
    rate_noise: list[float] | None = None  # rad/s


@dataclasses.dataclass
class SensingConfig:
    position: PositionSensingConfig = dataclasses.field(default_factory=PositionSensingConfig)
    onboard: OnboardSensingConfig = dataclasses.field(default_factory=OnboardSensingConfig)


@dataclasses.dataclass
class DownwashConfig:
    """The wake model (``environment.downwash.WakeModel``); ``rotor_radius`` 0: half the arm
    length, ``depth`` 0: 20 arm lengths."""

    enabled: bool | None = None
    rotor_radius: float | None = None
    depth: float | None = None
    jet_constant: float | None = None
    spreading_rate: float | None = None
    air_density: float | None = None


@dataclasses.dataclass
class DisturbanceConfig:
    """Bounds the world's disturbance acceleration stays within, which the safety layer's
    tracking tube assumes (``safety.tube``): m/s^2, [horizontal, vertical], every control
    tick's (``peak``) and every 0.25 s average's (``mean``)."""

    peak: list[float] | None = None
    mean: list[float] | None = None


@dataclasses.dataclass
class EnvironmentConfig:
    """The ``environment`` scenario key (docs/scenarios.md)."""

    preset: str = "ideal"
    seed: int = 0
    wind: WindConfig = dataclasses.field(default_factory=WindConfig)
    aerodynamics: AerodynamicsConfig = dataclasses.field(default_factory=AerodynamicsConfig)
    motors: MotorsConfig = dataclasses.field(default_factory=MotorsConfig)
    model_error: ModelErrorConfig = dataclasses.field(default_factory=ModelErrorConfig)
    sensing: SensingConfig = dataclasses.field(default_factory=SensingConfig)
    downwash: DownwashConfig = dataclasses.field(default_factory=DownwashConfig)
    disturbance: DisturbanceConfig = dataclasses.field(default_factory=DisturbanceConfig)


def given(config):
    """The figures set in a config (dataclass) as nested dicts, without the ``None`` ones."""
    out = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(value):
            value = given(value)
        if value is not None and value != {}:
            out[f.name] = value
    return out


def _typed(schema, values):
    hints = typing.get_type_hints(schema)
    return schema(**{name: _typed(hints[name], value) if isinstance(value, dict) else value
                     for name, value in values.items()})


def _check_multiple(value, period, key, low=0):
    ticks = value / period
    if abs(ticks - round(ticks)) > 1e-9 or round(ticks) < low:
        raise ValueError(f"environment.{key}: {value:g} s must be a whole multiple of rates.controller "
                         f"({period:g} s)" + (f", at least {low} of it" if low else ""))


def resolve_environment(config, vehicle, params, altitude, control_period, num_quads):
    """``(environment, ideal)`` of a run: ``config`` (EnvironmentConfig) over its preset, with
    every figure filled in and checked, and whether it adds nothing (:func:`is_ideal`).
    ``vehicle``: the quadrotor preset name; ``params``: its QuadrotorParams; ``altitude``: m,
    the initial VRB altitude; ``control_period``: s; ``num_quads``: N. ValueError naming the
    key (``environment.<key>: ...``)."""
    figures = preset_figures(config.preset, vehicle)
    for section, values in given(config).items():
        if section in ("preset", "seed"):
            continue
        figures[section] = _deep(figures[section], values)
    env = _typed(EnvironmentConfig, {**figures, "preset": config.preset, "seed": config.seed})
    wind, aero, downwash = env.wind, env.aerodynamics, env.downwash
    for name in ("peak", "mean"):
        value = getattr(env.disturbance, name)
        if len(value) != 2 or min(value) < 0:
            raise ValueError(f"environment.disturbance.{name}: expected [horizontal, vertical] m/s^2 >= 0, got {value}")
    if any(m > p for m, p in zip(env.disturbance.mean, env.disturbance.peak)):
        raise ValueError(f"environment.disturbance.mean: {env.disturbance.mean} exceeds the peak "
                         f"{env.disturbance.peak} (an average is at most the largest sample)")
    for key in ("wind.mean", "wind.turbulence", "aerodynamics.parasitic_drag", "sensing.position.noise",
                "sensing.position.drift", "sensing.position.common_drift", "sensing.onboard.velocity_noise",
                "sensing.onboard.attitude_noise", "sensing.onboard.rate_noise"):
        node = env
        for part in key.split("."):
            node = getattr(node, part)
        if len(node) != 3:
            raise ValueError(f"environment.{key}: expected 3 numbers, got {node}")
    if wind.length_scales and len(wind.length_scales) != 3:
        raise ValueError(f"environment.wind.length_scales: expected [] or [L_u, L_v, L_w], got {wind.length_scales}")
    if wind.altitude == 0:
        wind.altitude = float(altitude)
    if not wind.length_scales:
        if any(wind.turbulence) and wind.altitude <= 0:
            raise ValueError("environment.wind.altitude: MIL-F-8785C's length scales need an altitude above 0 "
                             "(or give wind.length_scales)")
        wind.length_scales = list(mil_length_scales(wind.altitude)) if wind.altitude > 0 else []
    if any(wind.turbulence) and not any(wind.mean):
        raise ValueError("environment.wind.turbulence: the gusts are carried by the mean wind (Taylor's "
                         "hypothesis); give wind.mean a speed above 0")
    _check_multiple(wind.period, control_period, "wind.period", low=1)
    if not 1 <= wind.modes <= MAX_MODES:
        raise ValueError(f"environment.wind.modes: expected 1..{MAX_MODES}, got {wind.modes}")
    if (any(wind.mean) or any(wind.turbulence)) and not aerodynamics(env).enabled:
        raise ValueError("environment.wind: wind acts on a quad through its aerodynamics, which are all zero "
                         "(set environment.aerodynamics)")
    if downwash.enabled and not (aero.inflow or aero.parasitic_drag[2]):
        raise ValueError("environment.downwash: the wake acts through the rotors' inflow drag and the vertical "
                         "parasitic drag, both zero (set environment.aerodynamics.inflow)")
    try:
        rotors = motors(env)
    except ValueError as error:
        raise ValueError(f"environment.motors: {error}") from None
    top = rotors.thrust_coefficient * rotors.max_speed ** 2
    if top * ROTOR_COUNT <= params.mass * params.gravity * (1.0 + env.model_error.mass_bias):
        raise ValueError(f"environment.motors.max_speed: {rotors.max_speed:g} rad/s gives {top:.3g} N per rotor, "
                         f"too little to hover the quadrotor")
    for name in ("mass", "inertia", "thrust", "torque"):
        bias, spread = getattr(env.model_error, f"{name}_bias"), getattr(env.model_error, f"{name}_spread")
        if not (-0.5 < bias - spread and bias + spread <= 1.0):
            raise ValueError(f"environment.model_error.{name}: bias {bias:g} +- spread {spread:g} must stay within "
                             f"(-0.5, 1] (a relative error)")
    position = env.sensing.position
    _check_multiple(position.latency, control_period, "sensing.position.latency")
    _check_multiple(env.sensing.onboard.latency, control_period, "sensing.onboard.latency")
    if position.period > control_period:
        _check_multiple(position.period, control_period, "sensing.position.period")
    if (any(position.drift) or any(position.common_drift)) and position.drift_time <= 0:
        raise ValueError("environment.sensing.position.drift_time: a drift needs a correlation time above 0")
    try:
        wake_model(env, params)
    except ValueError as error:
        raise ValueError(f"environment.downwash: {error}") from None
    return env, is_ideal(env, params, num_quads, control_period)


def _deep(base, values):
    out = dict(base)
    for key, value in values.items():
        out[key] = _deep(out[key], value) if isinstance(value, dict) else value
    return out


def aerodynamics(env):
    a = env.aerodynamics
    return Aerodynamics(tuple(a.parasitic_drag), a.rotor_drag, a.inflow, a.translational_lift, a.flapping)


def motors(env):
    m = env.motors
    return Motors(m.thrust_coefficient, m.time_constant, m.min_speed, m.max_speed or math.inf, m.noise)


def seeds(env):
    """Four independent seeds drawn from ``environment.seed``: of the model errors, the gusts,
    the sensing noise and the motor noise."""
    return [int(s.generate_state(1)[0]) for s in np.random.SeedSequence(env.seed).spawn(4)]


def plant_model(env, params, num_quads):
    """The PlantModel of the true quads, or None when the plant is Drake's quadrotor exactly
    (no model error, no aerodynamics, no motor lag or limits)."""
    e, rotors, aero = env.model_error, motors(env), aerodynamics(env)
    errors = [getattr(e, f"{name}_{kind}") for name in ("mass", "inertia", "thrust", "torque")
              for kind in ("bias", "spread")]
    if not any(errors) and not aero.enabled and not rotors.dynamic and rotors.max_speed == math.inf \
            and rotors.min_speed == 0:
        return None
    rng = np.random.default_rng(seeds(env)[0])

    def factors(name, shape):
        bias, spread = getattr(e, f"{name}_bias"), getattr(e, f"{name}_spread")
        return 1.0 + bias + spread * rng.uniform(-1.0, 1.0, shape)
    inertia = params.inertia_matrix
    if np.any(inertia != np.diag(np.diag(inertia))):
        raise ValueError("environment: the plant model needs a principal-axes (diagonal) quadrotor inertia")
    return PlantModel(params, params.mass * factors("mass", num_quads),
                      np.diag(inertia) * factors("inertia", (num_quads, 1)),
                      factors("thrust", (num_quads, ROTOR_COUNT)), factors("torque", (num_quads, ROTOR_COUNT)),
                      aero, rotors)


def sensor_channels(env, control_period):
    """``(position Channel, onboard Channel)`` of the estimate, or None when the controller
    reads the true state."""
    p, o = env.sensing.position, env.sensing.onboard
    position = Channel(POSITION_COMPONENTS, max(1, int(round(p.period / control_period))),
                       int(round(p.latency / control_period)), tuple(p.noise), tuple(p.drift), p.drift_time,
                       bool(p.predicted), tuple(p.common_drift))
    onboard = Channel(ONBOARD_COMPONENTS, 1, int(round(o.latency / control_period)),
                      tuple(o.attitude_noise) + tuple(o.velocity_noise) + tuple(o.rate_noise))
    if position.exact and onboard.exact:
        return None
    return position, onboard


def turbulence_field(env):
    """The run's TurbulenceField, or None without turbulence."""
    w = env.wind
    if not any(w.turbulence):
        return None
    return TurbulenceField.dryden(w.mean, w.turbulence, w.length_scales, w.modes,
                                  np.random.default_rng(seeds(env)[1]))


def wake_model(env, params):
    """The WakeModel, or None without downwash."""
    d = env.downwash
    if not d.enabled:
        return None
    return WakeModel(d.rotor_radius or 0.5 * params.arm_length, d.depth or 20.0 * params.arm_length,
                     d.jet_constant, d.spreading_rate, d.air_density)


def is_ideal(env, params, num_quads, control_period):
    """True if the environment adds nothing to the diagram."""
    return (plant_model(env, params, num_quads) is None and sensor_channels(env, control_period) is None
            and not any(env.wind.mean) and not any(env.wind.turbulence) and not env.downwash.enabled)
