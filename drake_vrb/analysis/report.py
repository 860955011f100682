"""The analysis of a scenario, as ``drake-vrb analyze`` runs it: modes, the operator's
bandwidth, disturbance gains, packed-formation spread and rate and latency limits, as a dict
(written to ``analysis.json``) and figures.
"""

import time

import numpy as np
import scipy.sparse as sp
from scipy.spatial.distance import pdist
from threadpoolctl import threadpool_limits

from drake_vrb.analysis.assembly import default_outputs, linearize_swarm
from drake_vrb.analysis.flight_core import continuous_loop, margins
from drake_vrb.analysis.frequency import bandwidth, frequency_grid, low_frequency_delay, peak, responses
from drake_vrb.analysis.modes import FAMILY_NAMES, eigenvalues, grouped, stability
from drake_vrb.analysis.operating_point import analysis_scenario, simulated_diagram, trimmed_diagram
from drake_vrb.analysis.string_stability import study
from drake_vrb.math.layouts import EULER_YAW, FILTERED_NAMES, FLAT_SIZE, STATE_SIZE, VRB_EULER_OFFSET
from drake_vrb.quadrotor.linearization import sampled_closed_loop_eigenvalues

# stick axis -> (its index, the filtered entry, what it commands)
STICK_AXES = {"pitch": (1, "pitch", "forward speed (m/s)"), "roll": (0, "roll", "speed to the right (m/s)"),
              "throttle": (3, "throttle", "climb rate (m/s)"), "yaw_rate": (2, "yaw_rate", "yaw rate (rad/s)")}
PACKED_SPACINGS = (0.8, 0.85)


def mode_row(mode):
    """A Mode for analysis.json (lambda null for z = 0: a state gone after one step)."""
    lam = [mode.lam.real, mode.lam.imag] if np.isfinite(mode.lam.real) else None
    return {"family": FAMILY_NAMES.get(mode.family, mode.family), "z": [mode.z.real, mode.z.imag],
            "lambda": lam, "damping": mode.damping, "time_constant": mode.time_constant,
            "frequency_hz": mode.frequency, "count": mode.count, "quads": len(mode.quads)}


def _axis_rows(yaw, n_states, base, velocity_offset, yaw_rate_index):
    """``{axis: (n,) row}`` of forward, right and climb velocity and yaw rate for a block whose
    velocity starts at ``base + velocity_offset`` (world) and yaw rate is at ``yaw_rate_index``."""
    c, s = np.cos(yaw), np.sin(yaw)
    rows = {}
    for axis, weights in (("pitch", (c, s, 0.0)), ("roll", (s, -c, 0.0)), ("throttle", (0.0, 0.0, 1.0))):
        row = np.zeros(n_states)
        row[base + velocity_offset:base + velocity_offset + 3] = weights
        rows[axis] = row
    row = np.zeros(n_states)
    row[yaw_rate_index] = 1.0
    rows["yaw_rate"] = row
    return rows


def operator_requests(lin, yaw, quad):
    """Frequency-response requests (``frequency.responses``) of every stick axis to the
    filtered stick, the VRB and quad ``quad``: ``{(axis, stage): request}``."""
    vrb_rows = _axis_rows(yaw, lin.C["vrb_jet"].shape[0], 0, 3, VRB_EULER_OFFSET + 3 + 2)
    quad_rows = _axis_rows(yaw, lin.C["state"].shape[0], STATE_SIZE * quad, 6, STATE_SIZE * quad + 11)
    requests = {}
    for axis, (column, filtered_name, _) in STICK_AXES.items():
        if "filtered_command" in lin.C:
            pick = np.zeros(len(FILTERED_NAMES))
            pick[FILTERED_NAMES.index(filtered_name)] = 1.0
            requests[(axis, "stick filter")] = ("stick", [column], sp.csr_matrix(pick) @ lin.C["filtered_command"])
        requests[(axis, "VRB")] = ("stick", [column], sp.csr_matrix(vrb_rows[axis]) @ lin.C["vrb_jet"])
        requests[(axis, f"quad {quad}")] = ("stick", [column], sp.csr_matrix(quad_rows[axis]) @ lin.C["state"])
    return requests


def operator_summary(omegas, bode):
    """Per stick axis and stage: DC gain, bandwidth (Hz), low-frequency delay (ms) and the part
    of it the stage adds (the VRB's: its C4 chain, 1/a + 3/alpha)."""
    out = {axis: {"commands": meaning} for axis, (_, _, meaning) in STICK_AXES.items()}
    previous = {}
    for (axis, stage), gains in bode.items():  # in signal order: stick filter, VRB, quad
        width = bandwidth(omegas, gains)
        delay = 1e3 * low_frequency_delay(omegas, gains)
        out[axis][stage] = {"dc_gain": float(abs(gains[0])),
                            "bandwidth_hz": None if width is None else width / (2 * np.pi),
                            "delay_ms": delay, "delay_added_ms": delay - previous.get(axis, 0.0)}
        previous[axis] = delay
    return out


def disturbance_requests(lin, sources):
    """Requests of a force and a flow disturbance on each quad of ``sources`` to every quad's position."""
    n = lin.num_quads
    positions = sp.kron(sp.identity(n), sp.csr_matrix(np.eye(STATE_SIZE)[:3])) @ lin.C["state"]
    return {(name, k): (name, list(range(3 * k, 3 * k + 3)), positions)
            for name in ("external_force", "flow_disturbance") if name in lin.B for k in sources}


def disturbance_summary(omegas, responses_by_key, n):
    """Force (m/N) and flow-disturbance (m per m/s) peak gains from quad k to every quad."""
    out, bode = {}, {}
    units = {"external_force": "m/N", "flow_disturbance": "m per m/s"}
    for (name, k), G in responses_by_key.items():
        per_quad = np.linalg.svd(G.reshape(len(omegas), n, 3, 3), compute_uv=False)[..., 0]
        own = per_quad[:, k]
        others = np.delete(per_quad.max(axis=0), k)
        out[f"{name} on quad {k}"] = {"unit": units[name], "self_peak": float(own.max()),
                                      "self_peak_at_hz": peak(omegas, own)[1] / (2 * np.pi),
                                      "largest_other_peak": float(others.max(initial=0.0)),
                                      "quads_moved": int(np.count_nonzero(others > 1e-12))}
        bode[(name, k)] = own
    return out, bode


@threadpool_limits.wrap(limits=1, user_api="blas")
def analyze(scenario, at=None, cruise=None, yaw_rate=None, min_damping=0.5, packed=True, log=print):
    """Everything ``drake-vrb analyze`` reports, as ``(report dict, figure data)``.

    numpy's BLAS runs single-threaded meanwhile (as in ``run_simulation``): the matrices are
    small or sparse, and BLAS threads on a busy machine made a dense 375 x 375 eigenvalue problem
    30 times slower."""
    started = time.perf_counter()
    scenario, adjustments = analysis_scenario(scenario)
    H = scenario.config.rates.planning
    if at is not None:
        diagram, context, point = simulated_diagram(scenario, at)
    else:
        diagram, context, point = trimmed_diagram(scenario, cruise if cruise is not None else (0, 0, 0),
                                                  yaw_rate or 0.0)
    log(f"operating point: {point.description}")
    outputs = default_outputs(diagram)
    if diagram.HasSubsystemNamed("joystick_filter"):
        outputs["filtered_command"] = ("joystick_filter", "filtered_command")
    lin = linearize_swarm(diagram, context, H, outputs=outputs)
    lin.operating_point = point
    linearized = time.perf_counter() - started
    log(f"linearized {lin.num_states} states in {linearized:.1f} s")
    modes = eigenvalues(lin)
    groups = grouped(modes)
    verdict = stability(modes)
    n = scenario.num_quads
    plant = diagram.GetSubsystemByName("plant")
    controller = diagram.GetSubsystemByName("controller")
    states = plant.swarm_state(plant.GetMyContextFromRoot(context))
    flats = np.array(controller.get_flat_reference_input_port().Eval(
        controller.GetMyContextFromRoot(context))).reshape(n, FLAT_SIZE)
    slots = scenario.library[scenario.config.initial_formation].positions
    centre = int(np.argmin(np.linalg.norm(slots - slots.mean(axis=0), axis=1)))
    report = {"scenario": str(scenario.source), "num_quads": n, "operating_point": point.description,
              "period": H, "control_period": scenario.config.rates.controller, "adjustments": adjustments,
              "states": lin.num_states, "stages": lin.stages, "left_out": lin.dropped,
              "drift_per_step": float(np.abs(lin.drift).max(initial=0.0)),
              "at_rest": point.kind == "hover" and float(np.abs(lin.drift).max(initial=0.0)) < 1e-12,
              "stability": {"spectral_radius": verdict["spectral_radius"], "stable": verdict["stable"],
                            "integrators": verdict["integrators"],
                            "slowest": mode_row(verdict["slowest"]) if verdict["slowest"] else None,
                            "least_damped": mode_row(verdict["least_damped"]) if verdict["least_damped"] else None},
              "modes": [mode_row(m) for m in groups]}
    if point.kind == "hover" and lin.stages.get("flight_core"):
        core = [m for m in modes if m.family in ("translation", "attitude") and 0 in m.quads and len(m.quads) == 1]
        reference = sampled_closed_loop_eigenvalues(scenario.config.rates.controller, scenario.params,
                                                    scenario.config.controller, states[0, :3], states[0, 5])
        steps = round(H / scenario.config.rates.controller)
        difference = max(min(abs(m.z - r ** steps) for r in reference) for m in core)
        report["hover_check"] = {"flight_core_vs_quadrotor_linearization": float(difference), "modes": len(core)}
    omegas = frequency_grid(H, points=100)
    figures = {"omegas": omegas, "modes": modes}
    requests = disturbance_requests(lin, sorted({0, centre}))
    if "stick" in lin.B:  # the sticks act in the VRB's heading frame at the operating point
        heading = float(np.array(diagram.GetOutputPort("vrb_jet").Eval(context))[VRB_EULER_OFFSET + EULER_YAW])
        requests.update(operator_requests(lin, heading, centre))
    results = dict(zip(requests, responses(lin, list(requests.values()), omegas)))
    if "stick" in lin.B:
        figures["operator"] = {key: G[:, 0, 0] for key, G in results.items() if key[0] in STICK_AXES}
        report["operator"] = operator_summary(omegas, figures["operator"])
    report["disturbances"], figures["disturbances"] = disturbance_summary(
        omegas, {key: G for key, G in results.items() if key[0] not in STICK_AXES}, n)
    spacing = float(pdist(slots).min()) if n > 1 else float("inf")
    report["formation_coupling"] = {"min_slot_spacing": spacing, "swarm_cutoff": scenario.config.fields.swarm_cutoff,
                                    "coupled_at_rest": spacing < scenario.config.fields.swarm_cutoff}
    tilt = np.hypot(states[:, 3], states[:, 4])
    worst = int(np.argmax(tilt))
    A, B, K = continuous_loop(scenario.params, scenario.config.controller, states[worst], flats[worst])
    report["margins"] = {"quad": worst, "min_damping": min_damping,
                         **margins(A, B, K, scenario.config.rates.controller, min_damping)}
    figures["loop"] = (A, B, K)
    if packed:
        report["packed_formations"] = study(scenario.config.fields, H, PACKED_SPACINGS, line_sizes=(2, 4, 8, 16))
    report["wall_time"] = time.perf_counter() - started
    return report, figures
