"""Teleoperation benchmark: input-to-setpoint latency and real-time margin.

1. Latency in simulated time (deterministic): a live operator source (the real
   ``LiveOperatorSource`` machinery with a scripted "device") steps full forward stick at
   ``t_step``; the rotor thrusts the plant receives (exported ``rotor_thrusts``, sampled at every
   controller tick) are compared with a run without the step.  Latency = first tick at which
   any rotor command differs, minus the tick at which the source accepted the sample; reported
   in seconds, planning ticks and controller ticks.  Also the time until the thrust change
   reaches 10 % of its value 1 s later (the stick filter and VRB dynamics shape that).
2. Latency in wall time (real time, MAVLink): a pymavlink ground station on loopback streams
   neutral MANUAL_CONTROL at 50 Hz, then full forward; the simulator runs at target real-time
   rate 1.0 and a monitor stamps the wall clock when the rotor command first changes.  Reported:
   send -> accepted by the source, send -> rotor command.
3. Real-time margin: simulated seconds per wall second of the teleop diagram (live source,
   headless; with and without the Meshcat visualizer) for N = 5 and N = 200, and the margin
   1 - 1/rtf (the fraction of each real-time second left idle; negative = cannot keep up).

Run: python benchmarks/bench_teleop_latency.py [--quads 5 200] [--duration 4]
"""

import argparse
import os
import pathlib
import socket
import threading
import time

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
from pydrake.systems.analysis import Simulator  # noqa: E402
from pydrake.systems.framework import DiagramBuilder, LeafSystem  # noqa: E402
from pydrake.systems.primitives import LogVectorOutput  # noqa: E402

from drake_vrb.diagram import build_swarm_diagram, initialize_context  # noqa: E402
from drake_vrb.operator_input import live, live_mavlink  # noqa: E402
from drake_vrb.operator_input import scripted as op  # noqa: E402
from drake_vrb.scenario import load_scenario  # noqa: E402

REPO = pathlib.Path(__file__).resolve().parent.parent
SCENARIOS = {5: REPO / "diagrams" / "paper_exp1_five_quads.yaml",
             200: REPO / "diagrams" / "paper_200_msl.yaml"}


class StepDevice(live.LiveOperatorSource):
    """Neutral sticks, then ``command`` from ``t_step`` on (None = never)."""

    def __init__(self, names, t_step, command, **kwargs):
        self.t_step, self.step_command = t_step, np.asarray(command, dtype=float)
        self.accepted_at = None
        super().__init__(names, **kwargs)

    def _poll(self, t):
        if self.t_step is not None and t >= self.t_step:
            if self.accepted_at is None:
                self.accepted_at = t
            return live.PollResult(command=self.step_command)
        return live.PollResult(command=op.NEUTRAL_COMMAND)


def live_scenario(path):
    scenario = load_scenario(path)
    scenario.config.operator = op.OperatorScript()  # the live source replaces the script
    return scenario


def build(scenario, source, meshcat=None, extra=()):
    builder = DiagramBuilder()
    swarm = builder.AddNamedSystem("swarm", build_swarm_diagram(scenario, meshcat=meshcat,
                                                                operator_source=source))
    for system in extra:
        builder.AddSystem(system)
        builder.Connect(swarm.GetOutputPort("rotor_thrusts"), system.get_input_port(0))
    return builder, swarm


def simulated_latency(scenario, t_step=1.0, horizon=1.0):
    controller_period = scenario.config.rates.controller
    runs = {}
    for label, step in (("baseline", None), ("step", t_step)):
        source = StepDevice(scenario.library.names, step, [0.0, 1.0, 0.0, 0.0],
                            period=scenario.config.rates.planning)
        builder, swarm = build(scenario, source)
        logger = LogVectorOutput(swarm.GetOutputPort("rotor_thrusts"), builder, controller_period)
        diagram = builder.Build()
        simulator = Simulator(diagram)
        context = simulator.get_mutable_context()
        initialize_context(swarm, context, scenario)
        simulator.Initialize()
        simulator.AdvanceTo(t_step + horizon)
        log = logger.FindLog(context)
        runs[label] = (log.sample_times().copy(), log.data().T.copy(), source.accepted_at)
    t, base, _ = runs["baseline"]
    _, stepped, accepted = runs["step"]
    difference = np.abs(stepped - base).max(axis=1)
    first = int(np.flatnonzero(difference > 1e-12)[0])
    latency = t[first] - accepted
    tenth = int(np.flatnonzero(difference >= 0.1 * difference[-1])[0])
    return {
        "accepted_at": accepted,
        "first_rotor_change_at": t[first],
        "latency_s": latency,
        "planning_ticks": latency / scenario.config.rates.planning,
        "controller_ticks": latency / controller_period,
        "ten_percent_s": t[tenth] - accepted,
    }


class RotorMonitor(LeafSystem):
    """Stamps the wall clock when the rotor command first moves away from its value at arming."""

    def __init__(self, size, period):
        super().__init__()
        self.DeclareVectorInputPort("rotor_thrusts", size)
        self.DeclarePeriodicPublishEvent(period, 0.0, self._publish)
        self.armed_value = None
        self.changed_wall = None
        self.arm = False
        # A full-stick step first moves the rotor commands by ~2e-4 N (N = 5, default gains);
        # 2e-5 N ignores the residual settling of the previous trial.
        self.threshold = 2e-5

    def _publish(self, context):
        value = self.get_input_port(0).Eval(context)
        if not self.arm or self.changed_wall is not None:
            return
        if self.armed_value is None:
            self.armed_value = value.copy()
        elif np.abs(value - self.armed_value).max() > self.threshold:
            self.changed_wall = time.perf_counter()


class StampedMavlink(live_mavlink.MavlinkManualControlSource):
    """Records the wall time of the first accepted sample with forward stick."""

    accepted_wall = None

    def _poll(self, t):
        result = super()._poll(t)
        if (self.accepted_wall is None and result.command is not None and result.command[1] > 0.5):
            self.accepted_wall = time.perf_counter()
        return result


def wall_latency(scenario, settle=1.0, trials=5):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    mavutil = live_mavlink.import_mavutil()
    results = []
    source = StampedMavlink(scenario.library.names, endpoint=f"udpin:127.0.0.1:{port}",
                            period=scenario.config.rates.planning)
    monitor = RotorMonitor(4 * scenario.num_quads, scenario.config.rates.controller)
    builder, swarm = build(scenario, source, extra=[monitor])
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    initialize_context(swarm, context, scenario)
    simulator.set_target_realtime_rate(1.0)
    simulator.Initialize()
    sender = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
    state = {"x": 0, "stop": False, "sent_wall": None}

    def stream():
        while not state["stop"]:
            x = state["x"]
            sender.mav.manual_control_send(1, x, 0, 500, 0, 0)
            if x and state["sent_wall"] is None:
                state["sent_wall"] = time.perf_counter()
            time.sleep(0.02)

    thread = threading.Thread(target=stream, daemon=True)
    thread.start()
    wall0, sim0 = time.perf_counter(), context.get_time()
    for _ in range(trials):
        # Neutral, let it settle, then arm the monitor and push the stick.
        state["x"] = 0
        simulator.AdvanceTo(context.get_time() + settle + 4.0)  # the VRB comes back to rest
        state["sent_wall"] = None
        source.accepted_wall, monitor.changed_wall, monitor.armed_value = None, None, None
        monitor.arm = True
        simulator.AdvanceTo(context.get_time() + 0.1)
        state["x"] = 1000
        deadline = context.get_time() + 1.0
        while monitor.changed_wall is None and context.get_time() < deadline:
            simulator.AdvanceTo(context.get_time() + scenario.config.rates.controller)
        monitor.arm = False
        if monitor.changed_wall is not None and state["sent_wall"] is not None:
            results.append((source.accepted_wall - state["sent_wall"],
                            monitor.changed_wall - state["sent_wall"]))
    rtf = (context.get_time() - sim0) / (time.perf_counter() - wall0)
    state["stop"] = True
    thread.join()
    source.close()
    sender.close()
    results = np.array(results)
    return {"trials": len(results), "to_source_ms": 1e3 * results[:, 0],
            "to_rotors_ms": 1e3 * results[:, 1], "real_time_factor": rtf}


def realtime_margin(scenario, duration, with_meshcat):
    meshcat = None
    if with_meshcat:
        from pydrake.geometry import Meshcat, MeshcatParams
        params = MeshcatParams()
        params.port = 0
        meshcat = Meshcat(params)
    source = StepDevice(scenario.library.names, 0.5, [0.0, 0.6, 0.2, 0.0],
                        period=scenario.config.rates.planning)
    builder, swarm = build(scenario, source, meshcat=meshcat)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    initialize_context(swarm, context, scenario)
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(duration)
    wall = time.perf_counter() - start
    rtf = duration / wall
    return rtf, 1.0 - 1.0 / rtf


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quads", type=int, nargs="+", default=[5, 200], choices=sorted(SCENARIOS))
    parser.add_argument("--duration", type=float, default=4.0, help="simulated s per margin run")
    parser.add_argument("--trials", type=int, default=5, help="wall-latency trials (N = 5)")
    parser.add_argument("--parts", nargs="+", default=["simulated", "wall", "margin"],
                        choices=["simulated", "wall", "margin"])
    args = parser.parse_args()

    five = live_scenario(SCENARIOS[5])
    if "simulated" in args.parts:
        print_simulated_latency(five)
    if "wall" in args.parts:
        print_wall_latency(five, args.trials)
    if "margin" in args.parts:
        print_margin(args.quads, args.duration)


def print_simulated_latency(five):
    sim = simulated_latency(five)
    rates = five.config.rates
    print(f"input-to-setpoint latency (simulated time, N = 5, planning 1/{round(1 / rates.planning)} s, "
          f"controller 1/{round(1 / rates.controller)} s):")
    print(f"  sample accepted at t = {sim['accepted_at']:.6f} s, first rotor change at "
          f"t = {sim['first_rotor_change_at']:.6f} s")
    print(f"  latency {1e3 * sim['latency_s']:.2f} ms = {sim['planning_ticks']:.1f} planning ticks = "
          f"{sim['controller_ticks']:.1f} controller ticks; 10 % of the response after "
          f"{1e3 * sim['ten_percent_s']:.0f} ms (stick filter + VRB dynamics)")


def print_wall_latency(five, trials):
    wall = wall_latency(five, trials=trials)
    if wall["trials"]:
        print(f"input-to-setpoint latency (wall clock, MAVLink loopback, real-time rate 1.0, "
              f"{wall['trials']} trials, achieved {wall['real_time_factor']:.2f}x):")
        print(f"  send -> accepted by source: median {np.median(wall['to_source_ms']):.1f} ms "
              f"(max {wall['to_source_ms'].max():.1f})")
        print(f"  send -> rotor command:      median {np.median(wall['to_rotors_ms']):.1f} ms "
              f"(max {wall['to_rotors_ms'].max():.1f})")
    else:
        print("wall-clock latency: no trial completed")


def print_margin(quads, duration):
    print(f"real-time margin ({duration:g} s simulated, live source, fastest possible):")
    for n in quads:
        scenario = live_scenario(SCENARIOS[n])
        for with_meshcat in (False, True):
            rtf, margin = realtime_margin(scenario, duration, with_meshcat)
            print(f"  N = {n:4d} {'with Meshcat' if with_meshcat else 'headless    '}: "
                  f"{rtf:6.2f}x real time, margin {100 * margin:+.0f} %"
                  + ("" if rtf >= 1 else "  -> cannot keep real time"))


if __name__ == "__main__":
    main()
