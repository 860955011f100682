"""The environment presets and the vehicles' rotor figures, with where each figure comes from.

A preset is every figure of the ``environment`` scenario key (``environment.config``); a
scenario names one and may set any figure over it. Aerodynamic and motor figures belong to the
vehicle, so a preset takes them from the scenario's ``quadrotor.preset``.

**Vehicles** (RotorPy 3.0, ``rotorpy/vehicles/*_params.py``):

* ``crazyflie``: RotorPy's Crazyflie 2.x (``crazyflie_params.py``: thrust coefficient from 14.5 g
  at 2500 rad/s, rotor and inflow drag after Forster 2015, parasitic drag 0 since 2025, motor
  time constant 0.072 s after Eschmann et al. 2024, speeds 0-2500 rad/s).
* ``drake_default`` (Drake's 0.775 kg QuadrotorPlant): RotorPy's AscTec Hummingbird
  (``hummingbird_params.py``, 0.5 kg, arm 0.17 m), the vehicle of RotorPy's nearest in size:
  its thrust, drag, lift and motor figures (time constant 0.005 s, speeds 0-1500 rad/s).

RotorPy's yaw-moment coefficient is not used: the yaw moment follows the quadrotor's own
``moment_constant / force_constant`` (``aerodynamics`` module).

**Presets:**

* ``ideal``: nothing (no wind, no aerodynamics, no motor lag, the controller's model exact, the
  true state known at once) -- the plant and diagram as without an environment, bit for bit.
* ``indoor_mocap``: a motion-capture hall. No wind. The vehicle's aerodynamics and motors.
  Model error: each quad's mass within +-3 % (batteries and payloads), inertia within +-10 %,
  each rotor's thrust and torque coefficients within +-5 % (propeller and motor spread) of what
  the controller assumes -- this project's figures, not measured. Position fixes at 128 Hz
  (motion capture runs at 100-300 Hz) 1/64 s = 15.6 ms old (5-25 ms end to end is usual;
  Preiss et al., Crazyswarm, ICRA 2017, measured 26 ms for 49 vehicles; Qualisys 6-7 ms at 200
  Hz) with 0.5 mm of noise (sub-millimetre: Vicon's static error is 0.15 mm, its dynamic error
  below 2 mm, Merriaux et al. 2017), held between fixes. The onboard estimate: velocity
  with 0.04 m/s of white noise at every control tick (RotorPy's ``MotionCapture`` velocity
  noise density 0.005 m/s per sqrt(Hz) at 128 Hz, sigma = density sqrt(f / 2)), no delay;
  attitude and rates exact (they come from the gyroscopes at kHz rates; RotorPy's densities
  would give 4 mrad and 4 mrad/s, which ``sensing.onboard.attitude_noise`` and ``rate_noise``
  add). Downwash on.
* ``outdoor_gps``: an open field. Mean wind 3 m/s along world +x with MIL-F-8785C low-altitude
  turbulence for that wind at 20 ft: ``sigma_w = 0.1 W_20 = 0.3`` m/s and
  ``sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4 = 0.59`` m/s (h = 10 ft, the model's
  floor), length scales from the flight altitude. Aerodynamics, motors, model error and
  downwash as indoors. Position fixes at 8 Hz (GNSS receivers give 5-10 Hz) 0.125 s late
  (PX4's default GNSS delay EKF2_GPS_DELAY is 110 ms), predicted between fixes by the
  estimator, with decimetre errors correlated over 60 s (a decimetre-class receiver such as
  a float-RTK or SBAS fix; a standalone receiver is at metres, RTK fixed at a centimetre): a
  drift of 0.1 m horizontally and 0.15 m vertically shared by every quad (satellite orbit and
  clock, ionosphere and troposphere: the bulk of a GNSS error budget, the same for receivers
  kilometres apart; Kaplan and Hegarty, *Understanding GPS/GNSS*, 3rd ed. 2017, ch. 7) plus
  each receiver's own 0.03 m horizontally and 0.05 m vertically (multipath) and 0.02 m of
  white noise. The onboard
  estimate: velocity 0.05 m/s of white noise (GNSS velocity accuracy of u-blox M8 receivers),
  attitude and rates as indoors.

**Disturbance bounds** (``disturbance``: what the safety layer's tracking tube assumes, m/s^2,
peak / 0.25 s mean, horizontal and vertical): about 1.3 times the largest the shipped
scenarios measured in each preset with ``monitoring.tube.TubeMonitor`` (the 200-quad letters,
the five-quad experiments and the pyramid choreography, seed 0): ``ideal`` 0.25 / 0.15
(measured up to 0.10 / 0.06 in the letters' transformations: the sample hold and the attitude
loop's lag; about 2.5 times, for a bound that small), ``indoor_mocap`` 3 / 2.25 and
2 / 1 (measured 2.1 / 1.7 and 1.3 / 0.7: rotor drag at the transformations' speeds and the
model error), ``outdoor_gps`` 5 / 4.5 and 2.5 / 1.75 (measured 4.3 / 3.9 and 2.0 / 1.3 on the
field course: the wind's drag on top). A run past them is reported (the guarantee does not cover it).
"""

import copy

# quadrotor.preset -> the figures of its rotors (RotorPy's, see the module docstring).
VEHICLES = {
    "crazyflie": {
        "aerodynamics": {"parasitic_drag": [0.0, 0.0, 0.0], "rotor_drag": 1.025e-6, "inflow": 7.553e-7,
                         "translational_lift": 0.0, "flapping": 0.0},
        "motors": {"thrust_coefficient": 2.3e-8, "time_constant": 0.072, "min_speed": 0.0, "max_speed": 2500.0,
                   "noise": 0.0},
    },
    "drake_default": {
        "aerodynamics": {"parasitic_drag": [0.5e-2, 0.5e-2, 1e-2], "rotor_drag": 1.19e-4, "inflow": 2.32e-4,
                         "translational_lift": 3.39e-3, "flapping": 0.0},
        "motors": {"thrust_coefficient": 5.57e-6, "time_constant": 0.005, "min_speed": 0.0, "max_speed": 1500.0,
                   "noise": 0.0},
    },
}

_NONE = {
    "wind": {"mean": [0.0, 0.0, 0.0], "turbulence": [0.0, 0.0, 0.0], "altitude": 0.0, "length_scales": [],
             "modes": 24, "period": 1.0 / 32.0},
    "aerodynamics": {"parasitic_drag": [0.0, 0.0, 0.0], "rotor_drag": 0.0, "inflow": 0.0, "translational_lift": 0.0,
                     "flapping": 0.0},
    "motors": {"time_constant": 0.0, "min_speed": 0.0, "max_speed": 0.0, "noise": 0.0},
    "model_error": {f"{name}_{kind}": 0.0 for name in ("mass", "inertia", "thrust", "torque")
                    for kind in ("bias", "spread")},
    "sensing": {
        "position": {"period": 0.0, "latency": 0.0, "noise": [0.0, 0.0, 0.0], "drift": [0.0, 0.0, 0.0],
                     "common_drift": [0.0, 0.0, 0.0], "drift_time": 60.0, "predicted": False},
        "onboard": {"latency": 0.0, "velocity_noise": [0.0, 0.0, 0.0], "attitude_noise": [0.0, 0.0, 0.0],
                    "rate_noise": [0.0, 0.0, 0.0]},
    },
    "downwash": {"enabled": False, "rotor_radius": 0.0, "depth": 0.0, "jet_constant": 5.8, "spreading_rate": 0.094,
                 "air_density": 1.225},
    "disturbance": {"peak": [0.25, 0.25], "mean": [0.15, 0.15]},
}

_MODEL_ERROR = {"mass_spread": 0.03, "inertia_spread": 0.10, "thrust_spread": 0.05, "torque_spread": 0.05}
_ONBOARD = {"latency": 0.0, "attitude_noise": [0.0, 0.0, 0.0], "rate_noise": [0.0, 0.0, 0.0]}

_CHANGES = {
    "ideal": {},
    "indoor_mocap": {
        "model_error": _MODEL_ERROR,
        "sensing": {
            "position": {"period": 1.0 / 128.0, "latency": 1.0 / 64.0, "noise": [0.0005, 0.0005, 0.0005]},
            "onboard": {**_ONBOARD, "velocity_noise": [0.04, 0.04, 0.04]},
        },
        "downwash": {"enabled": True},
        "disturbance": {"peak": [3.0, 2.0], "mean": [2.25, 1.0]},
    },
    "outdoor_gps": {
        "wind": {"mean": [3.0, 0.0, 0.0], "turbulence": [0.59, 0.59, 0.3]},
        "model_error": _MODEL_ERROR,
        "sensing": {
            "position": {"period": 0.125, "latency": 0.125, "noise": [0.02, 0.02, 0.02], "drift": [0.03, 0.03, 0.05],
                         "common_drift": [0.1, 0.1, 0.15], "drift_time": 60.0, "predicted": True},
            "onboard": {**_ONBOARD, "velocity_noise": [0.05, 0.05, 0.05]},
        },
        "downwash": {"enabled": True},
        "disturbance": {"peak": [5.0, 2.5], "mean": [4.5, 1.75]},
    },
}

PRESETS = tuple(_CHANGES)


def merged(base, override):
    """``override`` over ``base``, mapping by mapping (a copy)."""
    out = copy.deepcopy(base)
    for key, value in override.items():
        out[key] = merged(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) \
            else copy.deepcopy(value)
    return out


def preset_figures(name, vehicle):
    """Every figure of preset ``name`` for the quadrotor preset ``vehicle`` as nested dicts
    (the keys of ``environment.config.EnvironmentConfig``); ValueError for an unknown name."""
    if name not in _CHANGES:
        raise ValueError(f"environment.preset: expected one of {list(PRESETS)}, got {name!r}")
    rotors = VEHICLES[vehicle]
    figures = merged(_NONE, {"motors": {"thrust_coefficient": rotors["motors"]["thrust_coefficient"]}})
    if name != "ideal":
        figures = merged(figures, rotors)
    return merged(figures, _CHANGES[name])
