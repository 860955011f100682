"""Real-time factor of the full swarm pipeline, headless, for several swarm sizes, with the
time per stage.

Every stage of ``build_swarm_diagram`` runs (scripted operator, joystick filter, VRB dynamics
with V1, formation planner with a formation switch, vector fields, composition, flatness
controller, vectorized plant, clearance monitor, the Meshcat visualizer recording the replay,
the log) exactly as ``drake-vrb simulate`` runs it (``run_simulation``, outputs written).
N = 5 and 200 fly the paper's scenarios; the other sizes fly M -> S letter libraries generated
here (text 'lattice' above 500 quads), with the 200-quad scenario's rates (64 Hz) and fields,
past two cylinders placed for each size: the letters of N quads 1 m apart span about
1.7 sqrt(N) m (110 m at N = 5000), so the cylinders sit just ahead of the letter's leading
edge, sized with it, and the front of the swarm parts round them during the run.

Each size runs in a fresh process so that its peak memory (max RSS) is its own ("peak MB";
"loop MB" is the peak before the outputs are written, i.e. without the replay's HTML).
"start s" is the time from that process's start to the first simulated step (imports, scenario
load with the formation generation, diagram build with the Meshcat scene), "start cpu" the CPU
time the process used until then. Wall times on a loaded machine include waiting for the CPU,
so the per-stage figures are CPU time: microseconds per control step spent in that stage's own
Python callbacks (exclusive of the stages it evaluates upstream); "framework" is the rest of the
loop's CPU time (Drake's event dispatch and port copies); the same by wall time is given too
(with the kernels on several threads, CPU time adds up every thread's). "RTF cpu" is the
real-time factor by the loop's CPU time, what an otherwise idle machine would give on one
thread. "plan" is the one-off planning
of the formation switch (the planner's cost, excluded from "RTF w/o plan" and "RTF cpu").
Sizes above --switch-up-to (default 5000) fly without the switch, marked so in the table: the
dense assignment's cost matrices alone are 3 GB at N = 10000 (set it higher once the planner
scales).

Every table opens with the machine it was measured on: the CPU model, the cores this process
may use, the kernels' thread setting (``--threads``, passed to each run as ``DRAKE_VRB_THREADS``)
and the load average before and after (``os.getloadavg()``: the machine may be shared, and wall
times then include waiting for the CPU). Besides the mean, every row gives its slowest simulated
second ("slow RTF": the real-time factor of the simulated second that took longest, by wall
time, and "slow cpu" by CPU time), which is what decides whether a show keeps up with real time.

Run:  python benchmarks/bench_swarm.py [--sizes 5 50 200 1000 5000 10000] [--duration 10] [--no-switch]
                                       [--switch-up-to N] [--frame-period S] [--scenario FILE ...]
                                       [--profile N] [--environment PRESET] [--threads K ...]
e.g.  python benchmarks/bench_swarm.py --sizes --scenario diagrams/show_5000.yaml --duration 60
"""

import argparse
import cProfile
import dataclasses
import functools
import json
import os
import pathlib
import platform
import pstats
import resource
import subprocess
import sys
import tempfile
import time

PROCESS_START = time.perf_counter()  # "start s" counts from here: imports, load, build, first step
REPO = pathlib.Path(__file__).resolve().parent.parent
SHIPPED = {5: REPO / "diagrams" / "paper_exp2_obstacles.yaml", 200: REPO / "diagrams" / "paper_200_msl.yaml"}

GENERATED = """
num_quads: {n}
formations: {library}
initial_vrb: {{position: [0.0, 0.0, 3.0], yaw: 0.0}}
obstacles:
  - {{center: [{x1:.3f}, {y1:.3f}], radius: {r1:.3f}}}
  - {{center: [{x2:.3f}, {y2:.3f}], radius: {r2:.3f}}}
operator:
  interpolation: linear
  joystick: [[0.0, 0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.8, 0.0, 0.0]]
  formation_requests: [{requests}]
duration: 10.0
vrb_dynamics: {{e1: 6.0, e3: {e3}}}
# The 200-quad scenario's rates (and, as it, the default fields), so that the sizes compare
# like for like.
rates: {{controller: 0.015625, planning: 0.015625}}
visualization: {{edges: false, period: {frame_period}}}
"""

LIBRARY = """
num_quads: {n}
safety_diameter: 0.6
transformation_duration: {duration}
formations:
  - {{name: M, generator: {{kind: text, text: M, spacing: 1.0}}}}
  - {{name: S, generator: {{kind: text, text: S, spacing: 1.0}}}}
"""

# Stage -> (module, class, callbacks). Each callback is timed exclusive of the callbacks it
# triggers upstream through port evaluation.
STAGES = {
    "operator": ("drake_vrb.operator_input.scripted", "ScriptedOperator", ("_calc_command", "_calc_request")),
    "joystick": ("drake_vrb.operator_input.stick_filter", "JoystickFilter", ("_update",)),
    "vrb_source": ("drake_vrb.vrb.sources", "VrbTeleopSource", ("_update",)),
    "planner": ("drake_vrb.formations.planner", "FormationPlanner",
                ("_update", "_calc_slot_targets", "_calc_formation_index", "_calc_slot_assignment",
                 "_calc_status")),
    "fields": ("drake_vrb.fields.field_system", "VectorFieldSystem", ("_update", "_calc_local_reference")),
    "composer": ("drake_vrb.vrb.kinematics", "VrbComposer", ("_calc_operator", "_calc_flat_reference")),
    "controller": ("drake_vrb.quadrotor.controller", "FlatnessController",
                   ("_calc_command", "_calc_output", "_sample_saturation", "_update")),
    "plant": ("drake_vrb.quadrotor.plant", "SwarmQuadrotorPlant", ("_rk4_update", "DoCalcTimeDerivatives")),
    "clearance": ("drake_vrb.monitoring.clearance", "ClearanceMonitor",
                  ("_count", "_calc_clearance", "_calc_obstacle_distances")),
    "safety": ("drake_vrb.safety.filter", "SafetyFilter",
               ("_calc_step", "_update", "_calc_flat_reference", "_calc_speed_scale", "_calc_status")),
    "visualizer": ("drake_vrb.monitoring.visualizer", "SwarmVisualizer", ("_publish",)),
    "wind": ("drake_vrb.environment.wind", "WindField", ("_calc_wind",)),
    "downwash": ("drake_vrb.environment.downwash", "DownwashField", ("_update",)),
    "sensor": ("drake_vrb.environment.sensing", "SwarmStateSensor", ("_update", "_calc_estimate")),
    "log": ("drake_vrb.monitoring.log", "SwarmLogger", ("_record",)),
    "faults": ("drake_vrb.faults.detection", "FaultDetector", ("_update",)),
}


class StageTimers:
    """Exclusive wall time per stage from wrapped LeafSystem callbacks (installed on the classes
    before the diagram is built: Drake binds the callbacks at declaration)."""

    def __init__(self):
        self.seconds = dict.fromkeys(STAGES, 0.0)       # CPU (all threads)
        self.wall_seconds = dict.fromkeys(STAGES, 0.0)
        self.plan_seconds = 0.0  # wall
        self.plan_cpu = 0.0
        self.plans = 0
        self.first_step = None  # perf_counter / process_time at the plant's first and last steps
        self.loop_peak_mb = 0.0
        self.last_step = None
        self.steps = []  # (simulated time, perf_counter, process_time) at every plant step
        self._stack = []

    def install(self):
        import importlib

        for stage, (module_name, class_name, methods) in STAGES.items():
            module = importlib.import_module(module_name)
            cls = getattr(module, class_name, None)
            for name in methods:
                if cls is not None and name in vars(cls):
                    setattr(cls, name, self._wrap(stage, getattr(cls, name)))
        planner = importlib.import_module("drake_vrb.formations.planner")
        plan = planner.plan_transformation

        @functools.wraps(plan)
        def timed_plan(*args, **kwargs):
            start, start_cpu = time.perf_counter(), time.process_time()
            try:
                return plan(*args, **kwargs)
            finally:
                self.plan_seconds += time.perf_counter() - start
                self.plan_cpu += time.process_time() - start_cpu
                self.plans += 1
        planner.plan_transformation = timed_plan

    def _wrap(self, stage, function):
        stack, seconds, wall_seconds = self._stack, self.seconds, self.wall_seconds

        @functools.wraps(function)
        def timed(*args, **kwargs):
            if stage == "plant":
                now = (time.perf_counter(), time.process_time())
                self.first_step = self.first_step or now
                self.last_step = now
                self.steps.append((args[1].get_time(), *now))
                self.loop_peak_mb = peak_rss_mb()  # before any output is written
            stack.append((0.0, 0.0))
            start, start_wall = time.process_time(), time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                elapsed, elapsed_wall = time.process_time() - start, time.perf_counter() - start_wall
                children, children_wall = stack.pop()
                seconds[stage] += elapsed - children
                wall_seconds[stage] += elapsed_wall - children_wall
                if stack:
                    stack[-1] = (stack[-1][0] + elapsed, stack[-1][1] + elapsed_wall)
        return timed


def slowest_second(steps):
    """``(wall RTF, cpu RTF)`` of the slowest whole simulated second of ``steps`` ((simulated
    time, wall, cpu) at every plant step), or the whole run's when it is shorter than 2 s."""
    times = [t for t, _, _ in steps]
    marks = [next(k for k, t in enumerate(times) if t >= second - 1e-9)
             for second in range(int(times[0] + 1.0 - 1e-9), int(times[-1] + 1e-9) + 1)]
    if len(marks) < 2:
        marks = [0, len(steps) - 1]
    spans = [(steps[b][0] - steps[a][0], steps[b][1] - steps[a][1], steps[b][2] - steps[a][2])
             for a, b in zip(marks, marks[1:])]
    return (min(sim / max(wall, 1e-9) for sim, wall, _ in spans),
            min(sim / max(cpu, 1e-9) for sim, _, cpu in spans))


def machine():
    """The machine and the settings a table was measured with, one line."""
    model = platform.processor() or "unknown CPU"
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            model = next(line.split(":", 1)[1].strip() for line in cpuinfo if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return f"{model}, {os.cpu_count()} cores ({usable} usable), Python {platform.python_version()}"


def load():
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def generated_scenario(n, folder, switch=True, frame_period=0.0625):
    """The letters scenario of ``n`` quads (files written into ``folder``); obstacles sized and
    placed from the generated M."""
    from drake_vrb.feasibility import SMOOTHSTEP_PEAK_SPEED, farthest_moves
    from drake_vrb.formations.library import FormationLibrary
    from drake_vrb.quadrotor.params import QuadrotorParams
    from drake_vrb.safety.filter import SafetyParams

    library_path = folder / f"library_{n}.yaml"
    library_path.write_text(LIBRARY.format(n=n, duration=10.0))
    library = FormationLibrary.load(library_path)
    # The switch no faster than the safety layer brakes from (as the loader's note advises),
    # at least 10 s: a faster one is flown held back by the safety layer, not as planned.
    limit = SafetyParams().certifiable_speed(QuadrotorParams.drake_default())
    longest = max(move[0] for move in farthest_moves(library))
    duration = max(10.0, round(1.05 * SMOOTHSTEP_PEAK_SPEED * longest / limit))
    library_path.write_text(LIBRARY.format(n=n, duration=duration))
    letter = library["M"].positions
    lo, hi = letter.min(axis=0), letter.max(axis=0)
    height = hi[1] - lo[1]
    r1, r2 = 0.06 * height, 0.08 * height
    # Cylinder 1 one field cut-off (3 m) ahead of the leading edge, in the upper half; cylinder 2
    # farther on, in the lower half (met by the swarm's front only in longer runs).
    x1, y1 = hi[0] + 3.0 + r1, lo[1] + 0.7 * height
    x2, y2 = hi[0] + 0.5 * (hi[0] - lo[0]) + r2, lo[1] + 0.3 * height
    path = folder / f"scenario_{n}.yaml"
    path.write_text(GENERATED.format(n=n, library=library_path, x1=x1, y1=y1, r1=r1, x2=x2, y2=y2, r2=r2,
                                     requests="{time: 0.5, formation: S}" if switch else "",
                                     # a full yaw stick must not swing the outermost quads beyond
                                     # the thrust envelope (the loader checks it)
                                     e3=1.5 if n <= 5000 else 0.18,
                                     frame_period=frame_period))
    return path


def scenario_path(n, folder, switch, frame_period=0.0625):
    if n in SHIPPED:
        return SHIPPED[n]
    return generated_scenario(n, folder, switch, frame_period)


def peak_rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def measure(path, duration, out, safety=True, environment=None):
    """One run of ``path`` in this process (``safety=False``: without the safety layer;
    ``environment``: a preset in place of the scenario's): figures as a dict (see ``main``)."""
    timers = StageTimers()
    timers.install()
    from drake_vrb.environment.config import EnvironmentConfig
    from drake_vrb.scenario import load_scenario, resolve_scenario
    from drake_vrb.simulation import run_simulation

    start = time.perf_counter()
    scenario = load_scenario(path)
    if environment is not None:
        scenario = resolve_scenario(dataclasses.replace(scenario.config, environment=EnvironmentConfig(
            preset=environment)), scenario.source, scenario.base_dir)
    if not safety:
        config = dataclasses.replace(scenario.config, safety=dataclasses.replace(scenario.config.safety, enabled=False))
        scenario = dataclasses.replace(scenario, config=config)
    loaded = time.perf_counter()
    summary = run_simulation(scenario, out, duration=duration, progress=False)
    done = time.perf_counter()
    if summary["error"]:
        raise SystemExit(f"{path}: the run stopped early: {summary['error']}")
    steps = summary["simulated_time"] / scenario.config.rates.controller
    wall = summary["wall_time"]
    cpu = timers.last_step[1] - timers.first_step[1]
    slow_rtf, slow_cpu = slowest_second(timers.steps)
    from drake_vrb.math import compiled
    stage_us = {stage: 1e6 * seconds / steps for stage, seconds in timers.seconds.items()}
    stage_us["planner"] -= 1e6 * timers.plan_cpu / steps
    stage_us["framework"] = 1e6 * (cpu - timers.plan_cpu) / steps - sum(stage_us.values())
    stage_wall_us = {stage: 1e6 * seconds / steps for stage, seconds in timers.wall_seconds.items()}
    stage_wall_us["planner"] -= 1e6 * timers.plan_seconds / steps
    stage_wall_us["framework"] = (1e6 * (timers.last_step[0] - timers.first_step[0] - timers.plan_seconds) / steps
                                  - sum(stage_wall_us.values()))
    out = pathlib.Path(out)
    return {
        "n": scenario.num_quads,
        "safety": safety,
        "environment": scenario.environment.preset,
        "rms_tracking": summary["rms_tracking_error"],
        "p999_tracking": summary["tracking_error_p999"],
        "rate": 1.0 / scenario.config.rates.controller,
        "sim": summary["simulated_time"],
        "wall": wall,
        "rtf": summary["real_time_factor"],
        "slow_rtf": slow_rtf,
        "slow_cpu": slow_cpu,
        "threads": compiled.num_threads(),
        "rtf_no_plan": summary["simulated_time"] / max(wall - timers.plan_seconds, 1e-9),
        "rtf_cpu": summary["simulated_time"] / max(cpu - timers.plan_cpu, 1e-9),
        "us_step": 1e6 * (wall - timers.plan_seconds) / steps,
        "plan_s": timers.plan_seconds,
        "plan_cpu_s": timers.plan_cpu,
        "plans": timers.plans,
        "switch": bool(scenario.config.operator.formation_requests),
        "load_s": loaded - start,
        "first_step_s": timers.first_step[0] - PROCESS_START,
        "first_step_cpu_s": timers.first_step[1],  # process CPU time since its start
        "outputs_s": done - timers.last_step[0],
        "collisions": summary["collisions"],
        "min_clearance": summary["min_obstacle_clearance"],
        "min_separation": summary["min_separation"],
        "peak_mb": peak_rss_mb(),
        "loop_peak_mb": timers.loop_peak_mb,
        "log_mb": (out / "log.npz").stat().st_size / 1e6,
        "replay_mb": (out / "replay.html").stat().st_size / 1e6,
        "stages": stage_us,
        "stages_wall": stage_wall_us,
    }


def profile_simulation(path, duration):
    """cProfile of the simulation loop alone (no output writing), top entries by own time."""
    from pydrake.systems.analysis import Simulator
    from threadpoolctl import threadpool_limits

    from drake_vrb.diagram import build_swarm_diagram, initialize_context
    from drake_vrb.scenario import load_scenario
    from drake_vrb.simulation import headless_meshcat

    scenario = load_scenario(path)
    diagram = build_swarm_diagram(scenario, meshcat=headless_meshcat())
    simulator = Simulator(diagram)
    initialize_context(diagram, simulator.get_mutable_context(), scenario)
    diagram.GetSubsystemByName("visualizer").start_recording(live=False)
    simulator.Initialize()
    profiler = cProfile.Profile()
    with threadpool_limits(limits=1, user_api="blas"):  # as run_simulation
        profiler.enable()
        simulator.AdvanceTo(duration)
        profiler.disable()
    print(f"\nprofile of the simulation loop, N = {scenario.num_quads}, {duration} s simulated "
          f"(top 25 by own time):")
    pstats.Stats(profiler).sort_stats("tottime").print_stats(25)


def run_child(path, duration, safety=True, environment=None, threads=None):
    """``measure`` in a fresh interpreter (own peak memory), the kernels on ``threads`` threads
    (None: the default); returns its dict."""
    env = dict(os.environ)
    if threads is not None:
        env["DRAKE_VRB_THREADS"] = str(threads)
    with tempfile.TemporaryDirectory() as tmp:
        result = subprocess.run([sys.executable, __file__, "--child", str(path), "--duration", str(duration),
                                 "--out", tmp, *([] if safety else ["--no-safety"]),
                                 *([] if environment is None else ["--environment", environment])],
                                capture_output=True, text=True, env=env)
    if result.returncode:
        raise SystemExit(f"{path}: benchmark child failed:\n{result.stderr[-3000:]}")
    return json.loads(result.stdout.strip().splitlines()[-1])


def print_table(rows, loads):
    print(f"\n{machine()}; {loads[0]} before, {loads[1]} after")
    print(f"{'N':>6} {'threads':>7} {'environment':>12} {'switch':>6} {'Hz':>4} {'sim s':>5} {'wall s':>7} {'RTF':>6} "
          f"{'slow RTF':>8} {'slow cpu':>8} {'RTF w/o plan':>12} {'RTF cpu':>7} "
          f"{'us/step':>8} {'plan s':>7} {'plan cpu':>8} {'start s':>7} {'start cpu':>9} {'peak MB':>7} "
          f"{'loop MB':>7} {'log MB':>6} {'replay MB':>9} {'collisions':>10} {'RMS track mm':>12} "
          f"{'p99.9 mm':>8}")
    for r in rows:
        print(f"{r['n']:>6} {r['threads']:>7} {r['environment']:>12} {'yes' if r['switch'] else 'no':>6} "
              f"{r['rate']:>4.0f} {r['sim']:>5.1f} {r['wall']:>7.2f} {r['rtf']:>6.2f} {r['slow_rtf']:>8.2f} "
              f"{r['slow_cpu']:>8.2f} "
              f"{r['rtf_no_plan']:>12.2f} {r['rtf_cpu']:>7.2f} {r['us_step']:>8.0f} {r['plan_s']:>7.2f} "
              f"{r['plan_cpu_s']:>8.2f} {r['first_step_s']:>7.2f} {r['first_step_cpu_s']:>9.2f} "
              f"{r['peak_mb']:>7.0f} {r['loop_peak_mb']:>7.0f} {r['log_mb']:>6.1f} {r['replay_mb']:>9.1f} "
              f"{r['collisions']:>10} {1e3 * r['rms_tracking']:>12.2f} {1e3 * r['p999_tracking']:>8.2f}")
    names = list(rows[0]["stages"])
    for key, what in (("stages_wall", "Wall"), ("stages", "CPU (all threads)")):
        print(f"\n{what} time per control step by stage (us, exclusive):")
        print(f"{'N':>6} {'threads':>7} " + " ".join(f"{name:>10}" for name in names))
        for r in rows:
            print(f"{r['n']:>6} {r['threads']:>7} " + " ".join(f"{r[key][name]:>10.0f}" for name in names))


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="*", default=[5, 50, 200, 1000, 5000, 10000])
    parser.add_argument("--duration", type=float, default=10.0, help="simulated seconds per size")
    parser.add_argument("--no-switch", action="store_true",
                        help="generated scenarios without the formation switch (no transformation)")
    parser.add_argument("--switch-up-to", type=int, default=5000,
                        help="generated scenarios above this size fly without the formation switch")
    parser.add_argument("--frame-period", type=float, default=0.0625,
                        help="visualization.period of the generated scenarios (s; replay frames)")
    parser.add_argument("--scenario", type=pathlib.Path, nargs="*", default=[],
                        help="also run these scenario files")
    parser.add_argument("--profile", type=int, default=None, help="also print the cProfile of this size")
    parser.add_argument("--no-safety", action="store_true", help="fly without the safety layer (for its cost)")
    parser.add_argument("--environment", default=None,
                        help="fly every scenario in this environment preset (ideal, indoor_mocap, outdoor_gps)")
    parser.add_argument("--threads", type=int, nargs="*", default=[None],
                        help="run every size with the kernels on each of these thread counts (default: all cores)")
    parser.add_argument("--child", type=pathlib.Path, help=argparse.SUPPRESS)
    parser.add_argument("--out", type=pathlib.Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(measure(args.child, args.duration, args.out, safety=not args.no_safety,
                                 environment=args.environment)))
        return
    rows = []
    loads = [load()]
    with tempfile.TemporaryDirectory() as tmp:
        folder = pathlib.Path(tmp)
        paths = [scenario_path(n, folder, not args.no_switch and (n in SHIPPED or n <= args.switch_up_to),
                               args.frame_period) for n in args.sizes] + [path.resolve() for path in args.scenario]
        for path in paths:
            for threads in args.threads:
                rows.append(run_child(path, args.duration, safety=not args.no_safety, environment=args.environment,
                                      threads=threads))
                print(f"  N = {rows[-1]['n']}, {rows[-1]['threads']} threads: {rows[-1]['rtf']:.2f}x real time "
                      f"(slowest second {rows[-1]['slow_rtf']:.2f}x; {load()})", file=sys.stderr, flush=True)
        loads.append(load())
        if rows:
            print_table(rows, loads)
        if args.profile:
            profile_simulation(scenario_path(args.profile, folder, not args.no_switch, args.frame_period),
                               args.duration)


if __name__ == "__main__":
    main()
