"""The same Crazyflie-class quadrotor on the same circle in the same wind, flown in drake-vrb and
in RotorPy (``pip install rotorpy``): position-error statistics and rotor-speed traces side by
side.

The vehicle is RotorPy's Crazyflie (``rotorpy/vehicles/crazyflie_params.py``: 30 g, its inertia
-- Izz lowered by 1 % to Ixx + Iyy, the most a real body can have --, thrust and yaw
coefficients, rotor and inflow drag, motor time constant 0.072 s, 0-2500 rad/s) with its rotors
in Drake's "+" layout in both simulators (drake-vrb's plant has that layout;
RotorPy takes any rotor positions). drake-vrb flies it with its plant model
(``quadrotor.plant_model``: RotorPy's wrench, the motor lag solved exactly, RK4 at 1/128 s) and
its FlatnessController; RotorPy with its ``Multirotor`` (``solve_ivp`` RK45 per step, here with
tight tolerances rtol 1e-9 / atol 1e-12 so that its integration error is not the difference)
and its ``SE3Control`` at the same 128 Hz, both controllers with RotorPy's Crazyflie gains
(kp 6.5 / 15, kd 4 / 9, attitude 310 and 57 per unit inertia). The wind is one draw of
drake-vrb's Dryden field (MIL-F-8785C, 2 m/s mean along x, sigma 0.4 / 0.4 / 0.2 m/s,
length scales at 1.5 m) plus the mean, handed to RotorPy through its wind interface
(``update(t, position)``) and to drake-vrb's plant through its ``wind_velocity`` port (sampled
every step, as RotorPy does), so both fly through the same gusts: RotorPy's own ``DrydenGust``
gives each vehicle independent filtered noise (and in rotorpy 3.0 needs torch to import).

Cases: hover in the mean wind (the aerodynamic anchor: the steady rotor speeds and tilt come
from the wrench alone), the circle (1 m radius, 4 s a lap, 1.6 m/s) without wind and in wind
and turbulence, each simulator with its own controller (drake-vrb feeds forward the flatness
body rates and accelerations, RotorPy only the yaw rate), and the windy circle once more with
RotorPy's vehicle flown by drake-vrb's control law (``FlatnessControllerForRotorpy``), so that
the two plants alone differ. The first lap's start-up is left out of the statistics.

Run:  python benchmarks/bench_rotorpy.py [--duration 12] [--seed 1] [--out DIR]
"""

import argparse
import json
import math
import pathlib
import time

import numpy as np

RATE = 128  # Hz, both controllers and RotorPy's simulator step
SETTLE = 4.0  # s left out of the statistics
CENTRE, RADIUS, LAP = np.array([0.0, 0.0, 1.5]), 1.0, 4.0
MEAN = np.array([2.0, 0.0, 0.0])
SIGMA = np.array([0.4, 0.4, 0.2])


def crazyflie():
    """``(rotorpy params dict in Drake's "+" layout, drake-vrb QuadrotorParams, environment
    config)`` of RotorPy's Crazyflie."""
    from rotorpy.vehicles.crazyflie_params import quad_params

    from drake_vrb.environment.config import AerodynamicsConfig, EnvironmentConfig, MotorsConfig
    from drake_vrb.quadrotor.params import QuadrotorParams

    rp = dict(quad_params)
    # RotorPy's Izz 2.89e-5 exceeds Ixx + Iyy = 2.86e-5, which no mass distribution has (the
    # triangle inequality that QuadrotorParams checks): both fly Ixx + Iyy.
    rp["Izz"] = min(rp["Izz"], rp["Ixx"] + rp["Iyy"])
    arm = float(np.linalg.norm(rp["rotor_pos"]["r1"]))
    rp["rotor_pos"] = {f"r{j + 1}": arm * np.array(v) for j, v in enumerate(([1, 0, 0], [0, 1, 0], [-1, 0, 0],
                                                                             [0, -1, 0]))}
    rp["rotor_directions"] = np.array([1, -1, 1, -1])
    params = QuadrotorParams(mass=rp["mass"], arm_length=arm,
                             inertia=((rp["Ixx"], 0, 0), (0, rp["Iyy"], 0), (0, 0, rp["Izz"])),
                             force_constant=1.0, moment_constant=rp["k_m"] / rp["k_eta"],
                             max_rotor_thrust=rp["k_eta"] * rp["rotor_speed_max"] ** 2)
    environment = EnvironmentConfig(
        preset="ideal",
        aerodynamics=AerodynamicsConfig(parasitic_drag=[rp["c_Dx"], rp["c_Dy"], rp["c_Dz"]], rotor_drag=rp["k_d"],
                                        inflow=rp["k_z"], translational_lift=rp["k_h"], flapping=rp["k_flap"]),
        motors=MotorsConfig(thrust_coefficient=rp["k_eta"], time_constant=rp["tau_m"],
                            min_speed=rp["rotor_speed_min"], max_speed=rp["rotor_speed_max"], noise=0.0))
    return rp, params, environment


def circle_jets(t, moving):
    """``(1, 5, 4)`` flat outputs of the circle (or of hovering at its start), exact."""
    w = 2 * math.pi / LAP if moving else 0.0
    jets = np.zeros((1, 5, 4))
    for k in range(5):
        c, s = (w ** k) * math.cos(w * t + k * math.pi / 2), (w ** k) * math.sin(w * t + k * math.pi / 2)
        jets[0, k, :2] = RADIUS * np.array([c, s]) if (k or moving) else [RADIUS, 0.0]
    jets[0, 0, :3] += CENTRE
    if not moving:
        jets[0, 1:, :3] = 0.0
    return jets


GAINS = {"kp": [6.5, 6.5, 15.0], "kv": [4.0, 4.0, 9.0], "kR": [310.0] * 3, "kw": [57.0] * 3}  # RotorPy's Crazyflie


def fly_drake_vrb(params, environment, field, moving, duration):
    """``(t, positions (T, 3), references (T, 3), rotor speeds (T, 4))`` at 128 Hz."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput

    from drake_vrb.environment.config import plant_model, resolve_environment
    from drake_vrb.environment.wind import WindField
    from drake_vrb.quadrotor.controller import FlatnessController, FlatTrajectorySource
    from drake_vrb.quadrotor.flatness import flat_to_state_and_input
    from drake_vrb.quadrotor.plant import SwarmQuadrotorPlant
    from drake_vrb.quadrotor.se3 import ControllerGains

    h = 1.0 / RATE
    env, _ = resolve_environment(environment, "crazyflie", params, CENTRE[2], h, 1)
    model = plant_model(env, params, 1)
    gains = ControllerGains(**GAINS)
    builder = DiagramBuilder()
    plant = builder.AddSystem(SwarmQuadrotorPlant(1, params, time_step=h, model=model))
    controller = builder.AddSystem(FlatnessController(1, params, gains, saturation_sample_period=h))
    source = builder.AddSystem(FlatTrajectorySource(1, lambda t: circle_jets(t, moving)))
    wind = builder.AddSystem(WindField(1, MEAN if field is not None else np.zeros(3), field, period=h))
    builder.Connect(source.get_flat_reference_output_port(), controller.get_flat_reference_input_port())
    builder.Connect(controller.get_rotor_thrusts_output_port(), plant.get_rotor_thrusts_input_port())
    builder.Connect(plant.get_state_output_port(), controller.get_state_input_port())
    builder.Connect(plant.get_state_output_port(), wind.get_state_input_port())
    builder.Connect(wind.get_wind_velocity_output_port(), plant.get_wind_velocity_input_port())
    states = LogVectorOutput(plant.get_state_output_port(), builder, h)
    speeds = LogVectorOutput(plant.get_rotor_speeds_output_port(), builder, h)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    start, u = flat_to_state_and_input(circle_jets(0.0, moving), params)
    plant.set_swarm_state(plant.GetMyMutableContextFromRoot(context), start)
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant_context.SetDiscreteState(1, np.sqrt(u[0] / env.motors.thrust_coefficient))
    simulator.AdvanceTo(duration)
    t = states.FindLog(context).sample_times()
    x = states.FindLog(context).data().T
    references = np.array([circle_jets(ti, moving)[0, 0, :3] for ti in t])
    return t, x[:, :3], references, speeds.FindLog(context).data().T, start, u


class SharedWind:
    """RotorPy's wind interface over drake-vrb's field: ``update(t, position)`` -> world wind."""

    def __init__(self, field):
        self.field = field

    def update(self, t, position):
        if self.field is None:
            return np.zeros(3)
        return MEAN + self.field.velocity(np.asarray(position, dtype=float)[None], t)[0]


class RotorpyTrajectory:
    """The same exact circle (or hover) in RotorPy's flat-output format."""

    def __init__(self, moving):
        self.moving = moving

    def update(self, t):
        jets = circle_jets(t, self.moving)[0]
        keys = ("x", "x_dot", "x_ddot", "x_dddot", "x_ddddot")
        out = {key: jets[k, :3].copy() for k, key in enumerate(keys)}
        out.update(yaw=0.0, yaw_dot=0.0, yaw_ddot=0.0)
        return out


class FlatnessControllerForRotorpy:
    """drake-vrb's controller step (``controller.controller_step``) as a RotorPy controller:
    RotorPy's state to Drake's layout, the rotor inputs to speed commands ``sqrt(u / k_eta)``,
    so RotorPy's vehicle flies under exactly the control law drake-vrb's plant flies under."""

    def __init__(self, params, gains, moving, k_eta):
        self.params, self.gains, self.moving, self.k_eta = params, gains, moving, k_eta

    def update(self, t, state, flat_output):
        from scipy.spatial.transform import Rotation

        from drake_vrb.math.rotations import body_rates_to_euler_rates, rotation_to_rpy
        from drake_vrb.quadrotor.controller import controller_step

        rpy = rotation_to_rpy(Rotation.from_quat(state["q"]).as_matrix()[None])
        drake_state = np.concatenate([state["x"], rpy[0], state["v"],
                                      body_rates_to_euler_rates(rpy, np.asarray(state["w"])[None])[0]])[None]
        u, _, _ = controller_step(circle_jets(t, self.moving), drake_state, self.params, self.gains)
        # RotorPy's result plotter reads these keys of every controller (not used in flight).
        return {"cmd_motor_speeds": np.sqrt(np.maximum(u[0], 0.0) / self.k_eta), "cmd_q": np.array([0, 0, 0, 1.0]),
                "cmd_thrust": float(u[0].sum()), "cmd_moment": np.zeros(3), "cmd_w": np.zeros(3),
                "cmd_v": np.zeros(3), "cmd_acc": np.zeros(3), "cmd_motor_thrusts": u[0].copy()}


def fly_rotorpy(rp, field, moving, duration, start, u, k_eta, controller=None):
    """RotorPy's Environment run (its SE3Control unless ``controller``): ``(t, positions,
    references, rotor speeds)``."""
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.environments import Environment
    from rotorpy.vehicles.multirotor import Multirotor
    from scipy.spatial.transform import Rotation

    from drake_vrb.math.rotations import euler_rates_to_body_rates, rotation_from_rpy

    R = rotation_from_rpy(start[:, 3:6])[0]
    initial = {"x": start[0, :3].copy(), "v": start[0, 6:9].copy(), "q": Rotation.from_matrix(R).as_quat(),
               "w": euler_rates_to_body_rates(start[:, 3:6], start[:, 9:12])[0],
               "wind": np.zeros(3), "rotor_speeds": np.sqrt(u[0] / k_eta)}
    vehicle = Multirotor(rp, initial_state=initial, control_abstraction="cmd_motor_speeds", aero=True,
                         integrator_kwargs={"method": "RK45", "rtol": 1e-9, "atol": 1e-12})
    sim = Environment(vehicle=vehicle, controller=controller or SE3Control(rp), trajectory=RotorpyTrajectory(moving),
                      wind_profile=SharedWind(field), sim_rate=RATE, safety_margin=0.0)
    result = sim.run(t_final=duration, use_mocap=False, terminate=False, plot=False, animate_bool=False)
    return (result["time"], result["state"]["x"], result["flat"]["x"], result["state"]["rotor_speeds"])


def statistics(t, positions, references):
    keep = t >= SETTLE - 1e-9
    error = positions[keep] - references[keep]
    norm = np.linalg.norm(error, axis=1)
    return {"rms_mm": 1e3 * float(np.sqrt(np.mean(norm ** 2))), "p999_mm": 1e3 * float(np.percentile(norm, 99.9)),
            "max_mm": 1e3 * float(norm.max()), "mean_xyz_mm": (1e3 * error.mean(axis=0)).round(2).tolist()}


def compare(case, drake, rotorpy):
    (t_d, x_d, r_d, w_d), (t_r, x_r, r_r, w_r) = drake, rotorpy
    n = min(len(t_d), len(t_r))
    keep = t_d[:n] >= SETTLE - 1e-9
    speed_gap = w_d[:n][keep] - w_r[:n][keep]
    return {
        "case": case,
        "drake_vrb": statistics(t_d, x_d, r_d),
        "rotorpy": statistics(t_r, x_r, r_r),
        "position_gap_rms_mm": 1e3 * float(np.sqrt(np.mean(np.sum((x_d[:n][keep] - x_r[:n][keep]) ** 2, axis=1)))),
        "rotor_speed_mean": {"drake_vrb": w_d[:n][keep].mean(axis=0).round(1).tolist(),
                             "rotorpy": w_r[:n][keep].mean(axis=0).round(1).tolist()},
        "rotor_speed_std": {"drake_vrb": w_d[:n][keep].std(axis=0).round(1).tolist(),
                            "rotorpy": w_r[:n][keep].std(axis=0).round(1).tolist()},
        "rotor_speed_gap_rms": float(np.sqrt(np.mean(speed_gap ** 2))),
        "rotor_speed_correlation": float(np.mean([np.corrcoef(w_d[:n][keep][:, j], w_r[:n][keep][:, j])[0, 1]
                                                  for j in range(4)])),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=12.0, help="simulated seconds per case")
    parser.add_argument("--seed", type=int, default=1, help="seed of the gust field")
    parser.add_argument("--out", type=pathlib.Path, default=None, help="write rotorpy_comparison.json and .npz here")
    args = parser.parse_args()
    from drake_vrb.environment.wind import TurbulenceField, mil_length_scales

    rp, params, environment = crazyflie()
    field = TurbulenceField.dryden(MEAN, SIGMA, mil_length_scales(CENTRE[2]), 32, np.random.default_rng(args.seed))
    rows, traces = [], {}
    from drake_vrb.quadrotor.se3 import ControllerGains

    ours = FlatnessControllerForRotorpy(params, ControllerGains(**GAINS), True, rp["k_eta"])
    for case, moving, wind, controller in (
            ("hover in 2 m/s wind", False, "mean", None), ("circle, no wind", True, None, None),
            ("circle, wind + turbulence", True, "gusts", None),
            ("same, one control law", True, "gusts", ours)):
        case_field = field if wind == "gusts" else None
        started = time.perf_counter()
        if wind == "mean":  # the mean alone: a field of zero gusts
            case_field = TurbulenceField(np.zeros((1, 3)), np.zeros((1, 3)), np.zeros(1), np.zeros(1))
        *drake, start, u = fly_drake_vrb(params, environment, case_field, moving, args.duration)
        drake_wall = time.perf_counter() - started
        started = time.perf_counter()
        rotorpy = fly_rotorpy(rp, case_field, moving, args.duration, start, u, rp["k_eta"], controller)
        rotorpy_wall = time.perf_counter() - started
        row = compare(case, drake, rotorpy)
        row["wall_s"] = {"drake_vrb": drake_wall, "rotorpy": rotorpy_wall}
        rows.append(row)
        traces[case] = {"drake_vrb": drake, "rotorpy": rotorpy}
        print(json.dumps(row), flush=True)
    print(f"\n{'case':28s} {'sim':>10s} {'RMS mm':>8s} {'p99.9 mm':>9s} {'max mm':>8s} {'mean rotor rad/s':>18s} "
          f"{'std rotor':>10s}")
    for row in rows:
        for sim in ("drake_vrb", "rotorpy"):
            s = row[sim]
            print(f"{row['case']:28s} {sim:>10s} {s['rms_mm']:8.2f} {s['p999_mm']:9.2f} {s['max_mm']:8.2f} "
                  f"{np.mean(row['rotor_speed_mean'][sim]):18.1f} {np.mean(row['rotor_speed_std'][sim]):10.1f}")
        print(f"{'':28s} gap: positions {row['position_gap_rms_mm']:.2f} mm RMS, rotor speeds "
              f"{row['rotor_speed_gap_rms']:.1f} rad/s RMS, correlation {row['rotor_speed_correlation']:.3f}")
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "rotorpy_comparison.json").write_text(json.dumps(rows, indent=1) + "\n")
        arrays = {f"{case}/{sim}/{name}": value for case, sims in traces.items() for sim, run in sims.items()
                  for name, value in zip(("t", "positions", "references", "rotor_speeds"), run)}
        np.savez_compressed(args.out / "rotorpy_traces.npz", **arrays)


if __name__ == "__main__":
    main()
