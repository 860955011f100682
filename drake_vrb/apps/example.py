"""``drake-vrb example``: one quadrotor flies a minimum-snap trajectory through keyframes.

Diagram (all Drake systems)::

    FlatTrajectorySource --flat_reference--> FlatnessController --rotor_thrusts--> SwarmQuadrotorPlant
      (MinSnapTrajectory:                      (flatness feed-forward              (Drake QuadrotorPlant
       x, y, z, yaw jets)                       + SE(3) feedback)                   dynamics, N = 1)
                                                      ^------------- state ------------------|
                                                                                              v
                                                                         SwarmVisualizer (Meshcat, recorded)

Writes ``replay.html`` (self-contained Meshcat replay), ``tracking.png`` (reference vs actual
position and the tracking error norm) and ``log.npz`` into ``--out``.
"""

import sys
import time

import numpy as np
from pydrake.geometry import Rgba
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from drake_vrb.apps.arguments import listen_address, open_meshcat, output_dir, seconds
from drake_vrb.math.layouts import DEFAULT_PERIOD, POSITION
from drake_vrb.monitoring.outputs import RunOutputs
from drake_vrb.monitoring.plots import plot_single_quad_tracking
from drake_vrb.monitoring.visualizer import SwarmVisualizer, write_static_html
from drake_vrb.quadrotor.controller import FlatnessController, FlatTrajectorySource
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.quadrotor.plant import SwarmQuadrotorPlant, hover_state
from drake_vrb.simulation import headless_meshcat
from drake_vrb.vrb.min_snap import MinSnapTrajectory, flat_jet_function

# Keyframes: times (s), positions [x, y, z] (m, world, z up), yaw (rad). A 3-D loop with a
# climb and a half turn of heading; rest at both ends (MinSnapTrajectory's default).
KEYFRAME_TIMES = np.array([0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0])
KEYFRAME_POSITIONS = np.array([
    [0.0, 0.0, 1.0],
    [1.5, 0.5, 1.5],
    [2.0, 2.0, 2.0],
    [0.5, 3.0, 1.5],
    [-1.0, 2.0, 1.2],
    [-1.0, 0.5, 1.5],
    [0.0, 0.0, 1.0],
])
KEYFRAME_YAWS = np.array([0.0, 0.5, 1.5, 2.5, 3.0, 1.5, 0.0])

VISUALIZATION_PERIOD = 1.0 / 32.0


def add_arguments(parser):
    parser.add_argument("--out", type=output_dir, default="out/single_quad",
                        help="output directory (default: %(default)s)")
    parser.add_argument("--meshcat", action="store_true",
                        help="serve Meshcat live (real time) and keep the server open until Ctrl-C")
    parser.add_argument("--listen", type=listen_address, default=None, metavar="ADDRESS",
                        help="address the Meshcat page listens on (default 127.0.0.1: this machine only)")
    parser.add_argument("--duration", type=seconds, default=None,
                        help="simulated time in s (default: the trajectory's 12 s plus 1 s of hover)")
    parser.add_argument("--params", choices=("drake_default", "crazyflie"), default="drake_default",
                        help="quadrotor preset (default: %(default)s)")


def keyframe_trajectory():
    """The example's ``MinSnapTrajectory`` over ``[x, y, z, yaw]`` (d = 4)."""
    return MinSnapTrajectory(KEYFRAME_TIMES, np.column_stack([KEYFRAME_POSITIONS, KEYFRAME_YAWS]))


def build(meshcat, params, trajectory):
    """Diagram of the closed loop and the visualizer; returns ``(diagram, parts)``."""
    builder = DiagramBuilder()
    source = builder.AddNamedSystem("reference", FlatTrajectorySource(1, flat_jet_function(trajectory)))
    controller = builder.AddNamedSystem("controller", FlatnessController(1, params, period=DEFAULT_PERIOD))
    plant = builder.AddNamedSystem("plant", SwarmQuadrotorPlant(1, params))
    visualizer = builder.AddNamedSystem(
        "visualizer", SwarmVisualizer(meshcat, 1, params, period=VISUALIZATION_PERIOD, show_vrb=False,
                                      trails=True))
    builder.Connect(source.get_flat_reference_output_port(), controller.get_flat_reference_input_port())
    builder.Connect(plant.get_state_output_port(), controller.get_state_input_port())
    builder.Connect(controller.get_rotor_thrusts_output_port(), plant.get_rotor_thrusts_input_port())
    builder.Connect(plant.get_state_output_port(), visualizer.get_state_input_port())
    # Log at the controller rate: enough to resolve the tracking error.
    state_log = LogVectorOutput(plant.get_state_output_port(), builder, DEFAULT_PERIOD)
    reference_log = LogVectorOutput(source.get_flat_reference_output_port(), builder, DEFAULT_PERIOD)
    diagram = builder.Build()
    parts = dict(source=source, controller=controller, plant=plant, visualizer=visualizer,
                 state_log=state_log, reference_log=reference_log)
    return diagram, parts


def simulate(meshcat, params, duration=None, realtime=False):
    """Fly the keyframe trajectory; returns a dict of results (arrays and counts)."""
    trajectory = keyframe_trajectory()
    duration = trajectory.duration + 1.0 if duration is None else float(duration)
    if not duration > 0:
        raise ValueError(f"duration: expected a positive number of seconds, got {duration!r}")
    diagram, parts = build(meshcat, params, trajectory)
    # The planned path, drawn once (a static line; the quad itself is animated).
    path_points = trajectory.jets(np.linspace(trajectory.start_time, trajectory.end_time, 400))[:, 0, :3]
    meshcat.SetLine("drake_vrb/reference_path", path_points.T, 2.0, Rgba(0.1, 0.4, 1.0, 1.0))

    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = parts["plant"].GetMyContextFromRoot(context)
    start = trajectory.jet(trajectory.start_time)[0]
    parts["plant"].set_swarm_state(plant_context, hover_state(start[None, :3], start[None, 3:4].ravel()))
    if realtime:
        simulator.set_target_realtime_rate(1.0)
    visualizer = parts["visualizer"]
    visualizer.start_recording(live=realtime)  # headless: record only (cheaper)
    simulator.AdvanceTo(duration)
    # The final state, so the replay ends where the simulation does.
    visualizer.ForcedPublish(visualizer.GetMyContextFromRoot(context))

    state_log = parts["state_log"].FindLog(context)
    reference_log = parts["reference_log"].FindLog(context)
    t = state_log.sample_times()
    states = state_log.data().T  # (T, 12)
    flat = reference_log.data().T.reshape(-1, 5, 4)  # (T, 5, 4)
    controller_context = parts["controller"].GetMyContextFromRoot(context)
    return dict(t=t, states=states, flat=flat, visualizer=visualizer, trajectory=trajectory,
                saturation_count=parts["controller"].saturation_count(controller_context),
                simulator=simulator)


def run(args):
    outputs = RunOutputs(args.out, ("replay.html", "tracking.png", "log.npz"))
    out = outputs.out_dir
    params = QuadrotorParams.preset(args.params)
    meshcat = open_meshcat(args.listen) if args.meshcat else headless_meshcat()
    result = simulate(meshcat, params, duration=args.duration, realtime=args.meshcat)
    t, states, flat = result["t"], result["states"], result["flat"]
    positions, reference = states[:, POSITION], flat[:, 0, :3]
    error = np.linalg.norm(positions - reference, axis=1)

    outputs.write("log.npz", lambda path: np.savez(path, t=t, states=states, flat_reference=flat,
                                                    tracking_error=error))
    outputs.write("tracking.png", lambda path: plot_single_quad_tracking(t, positions, reference, path))
    result["visualizer"].finish_recording()
    outputs.write("replay.html", lambda path: write_static_html(meshcat, path))
    print(f"simulated {t[-1]:.2f} s; position tracking error: max {1000 * error.max():.1f} mm, "
          f"RMS {1000 * np.sqrt(np.mean(error ** 2)):.1f} mm; rotor-clamped controller updates: "
          f"{result['saturation_count']}")
    for name in outputs.written:
        print(f"wrote {(out / name).resolve()}")
    for name, problem in outputs.errors.items():
        print(f"error: could not write {out / name}: {problem}", file=sys.stderr)
    if args.meshcat:
        print(f"Meshcat is live at {meshcat.web_url()} (the recording is loaded); Ctrl-C to quit.")
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    return 1 if outputs.errors else 0
