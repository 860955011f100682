"""``drake-vrb analyze``: linearize a scenario's whole swarm loop and report its modes, the
operator's bandwidth, how disturbances spread and the limits of the control rate and latency
(:mod:`drake_vrb.analysis`). Writes ``analysis.json`` and PNG figures into the output folder.
Exit codes: 0 success, 2 bad input (including an operating point that cannot be linearized)."""

import argparse
import pathlib
import sys

from drake_vrb.analysis.operating_point import OperatingPointError
from drake_vrb.analysis.plots import plot_disturbances, plot_margins, plot_modes, plot_operator, plot_packed
from drake_vrb.analysis.report import analyze
from drake_vrb.analysis.stage_models import LinearizationError
from drake_vrb.apps.arguments import fraction, output_dir, seconds
from drake_vrb.monitoring.interrupts import EXIT_BAD_INPUT
from drake_vrb.monitoring.log import json_safe
from drake_vrb.monitoring.outputs import OutputDirError, RunOutputs
from drake_vrb.scenario import ScenarioError, load_scenario

FILES = ("analysis.json", "modes.png", "operator_bode.png", "disturbances.png", "margins.png",
         "packed_formations.png")


def velocity(text):
    """``VX,VY,VZ`` in m/s."""
    parts = str(text).split(",")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != 3 or not all(abs(v) < 1e3 for v in values):
        raise argparse.ArgumentTypeError(f"expected VX,VY,VZ in m/s (three numbers), got {text!r}")
    return values


def rate(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a yaw rate in rad/s, got {text!r}") from None
    if not abs(value) < 1e3:
        raise argparse.ArgumentTypeError(f"expected a yaw rate in rad/s, got {text!r}")
    return value


def add_arguments(parser):
    parser.add_argument("scenario", help="scenario YAML")
    point = parser.add_mutually_exclusive_group()
    point.add_argument("--at", type=seconds, default=None, metavar="T",
                       help="linearize where the scenario's own flight is at T s (default: hovering in the initial "
                            "formation)")
    point.add_argument("--cruise", type=velocity, default=None, metavar="VX,VY,VZ",
                       help="linearize cruising at this VRB velocity (world, m/s)")
    point.add_argument("--turn", type=rate, default=None, metavar="RATE", help="linearize turning at RATE rad/s")
    parser.add_argument("--damping", type=fraction, default=0.5,
                        help="the least damping ratio the rate and latency limits ask for (default 0.5)")
    parser.add_argument("--no-packed", action="store_true",
                        help="skip the study of lines and lattices packed inside V3's cut-off")
    parser.add_argument("--out", type=output_dir, default=None,
                        help="output directory (default: out/<scenario>_analysis)")


def error(message):
    print(f"error: {message}", file=sys.stderr)
    return EXIT_BAD_INPUT


def run(args):
    path = pathlib.Path(args.scenario)
    try:
        scenario = load_scenario(path)
        report, figures = analyze(scenario, at=args.at, cruise=args.cruise, yaw_rate=args.turn,
                                  min_damping=args.damping, packed=not args.no_packed,
                                  log=lambda line: print(f"  {line}", file=sys.stderr))
    except (ScenarioError, LinearizationError, OperatingPointError) as problem:
        return error(problem)
    out_dir = args.out or pathlib.Path("out") / f"{path.stem}_analysis"
    try:
        outputs = RunOutputs(out_dir, FILES)
    except OutputDirError as problem:
        return error(problem)
    outputs.write_json("analysis.json", json_safe(report))
    control = scenario.config.rates.controller
    outputs.write("modes.png", lambda p: plot_modes(p, figures["modes"], report["period"]))
    if "operator" in figures:
        outputs.write("operator_bode.png", lambda p: plot_operator(p, figures["omegas"], figures["operator"],
                                                                   report["operator"]))
    outputs.write("disturbances.png", lambda p: plot_disturbances(p, figures["omegas"], figures["disturbances"],
                                                                  report["disturbances"]))
    outputs.write("margins.png", lambda p: plot_margins(p, figures["loop"], report["margins"], control))
    if "packed_formations" in report:
        outputs.write("packed_formations.png", lambda p: plot_packed(p, report["packed_formations"]))
    print_report(report)
    for name in outputs.written:
        print(f"  wrote {pathlib.Path(out_dir) / name}")
    for name, problem in outputs.errors.items():
        print(f"error: could not write {pathlib.Path(out_dir) / name}: {problem}", file=sys.stderr)
    return 1 if outputs.errors else 0


def _fmt(value, unit="", digits=3):
    return "-" if value is None else f"{value:.{digits}g}{unit}"


def print_report(report):
    """The analysis on stdout, a few lines per question."""
    print(f"{report['num_quads']} quads, {report['operating_point']}: {report['states']} states, one step "
          f"{report['period'] * 1e3:.4g} ms, linearized and analyzed in {report['wall_time']:.1f} s")
    for note in report["adjustments"]:
        print(f"  note: {note}")
    if report["operating_point"].startswith("hovering") and not report["at_rest"]:
        print(f"  note: not at rest here: the fields push the VRB or the references (up to "
              f"{report['drift_per_step']:.3g} per step); this is the linearization of the instant")
    s = report["stability"]
    print(f"modes: {'stable' if s['stable'] else 'NOT stable'} (spectral radius {s['spectral_radius']:.8f} apart from "
          f"the {s['integrators']} integrators of the VRB's position and yaw, which the operator flies)")
    print(f"  {'family':<46} {'lambda (1/s)':>22} {'damping':>8} {'tau (s)':>8} {'Hz':>7} {'count':>6}")
    for m in report["modes"]:
        lam = "z = 0 (one step)" if m["lambda"] is None else f"{m['lambda'][0]:+.4g} {m['lambda'][1]:+.4g}j"
        print(f"  {m['family']:<46} {lam:>22} {_fmt(m['damping']):>8} {_fmt(m['time_constant']):>8} "
              f"{m['frequency_hz']:>7.3g} {m['count']:>6}")
    for axis, entry in report.get("operator", {}).items():
        stages = [(k, v) for k, v in entry.items() if k != "commands"]
        text = "; ".join(f"{k}: DC {v['dc_gain']:.3g}, bandwidth {_fmt(v['bandwidth_hz'], ' Hz')}, delay "
                         f"{v['delay_ms']:.0f} ms ({round(v['delay_added_ms']) + 0:+d})" for k, v in stages)
        print(f"stick {axis} -> {entry['commands']}: {text}")
    for name, entry in report["disturbances"].items():
        print(f"{name}: its own position peak {entry['self_peak']:.3g} {entry['unit']} at "
              f"{entry['self_peak_at_hz']:.2g} Hz; any other quad {entry['largest_other_peak']:.3g} "
              f"({entry['quads_moved']} quads moved)")
    coupling = report["formation_coupling"]
    print(f"formation: slots at least {coupling['min_slot_spacing']:.3g} m apart, V3 cut-off "
          f"{coupling['swarm_cutoff']:.3g} m: {'coupled' if coupling['coupled_at_rest'] else 'no coupling'} at rest")
    for row in report.get("packed_formations", []):
        tail = (f"gain to others / own {row['largest_other_gain'] / row['self_gain']:.2f}" if row.get("stable")
                else "buckles (unstable rest)")
        limit = f", planning period limit {_fmt(row.get('period_limit'), ' s')}" if row.get("period_limit") else ""
        print(f"  packed {row['shape']} of {row['num_quads']} at {row['spacing']:g} m: spectral radius "
              f"{row['spectral_radius']:.4f}, {tail}{limit}")
    m = report["margins"]
    print(f"rate and latency limits (quad {m['quad']}'s loop): control period stable up to "
          f"{m['period_stable'] * 1e3:.3g} ms, damping >= {m['min_damping']:g} up to "
          f"{m['period_damped'] * 1e3:.3g} ms; "
          f"latency at {report['control_period'] * 1e3:.3g} ms: stable up to {m['delay_stable'] * 1e3:.3g} ms, "
          f"damped up to {m['delay_damped'] * 1e3:.3g} ms")
