"""Did a run stay inside the guarantee? The tracking tube's assumptions measured in flight.

The safety layer's tube (``safety.tube``) holds while each quad's disturbance acceleration and
the estimate's error stay within their bounds. :class:`TubeMonitor` measures both at every
control tick, per world axis as the tube is built: the disturbance is what the closed loop did
beyond the controller's command,

    d_k = (e'_(k+1) - e'_k) / h - a_fb,k,   a_fb,k = -kp (p^_k - r_k) - kv (v^_k - r'_k),

with ``e' = v - r'`` the true velocity error (the simulator's truth), and the estimate's error
and its average over the tube's WINDOW, and the estimate's error is ``p^ - p``, whole and less
the swarm's mean (the part the gap between two quads sees). It
also measures the tracking error ``|p - r|`` against the allowances the layer kept, and counts
the samples past each bound; a run's summary reports them (``tube`` in ``summary.json``).
"""

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_vrb.math.checks import check_num_quads, check_positive
from drake_vrb.math.layouts import FLAT_OUTPUTS, JET_SIZE, POSITION, STATE_SIZE, VELOCITY
from drake_vrb.safety.tube import WINDOW

# Entries of the tube output: peaks (m/s^2, m), then counts of (tick, quad) samples past a bound.
TUBE_NAMES = ("disturbance_horizontal", "disturbance_vertical", "mean_disturbance_horizontal",
              "mean_disturbance_vertical", "estimate_error_horizontal",
              "estimate_error_vertical", "own_estimate_error_horizontal", "own_estimate_error_vertical",
              "tracking_error", "disturbance_exceeded", "estimate_exceeded", "pair_allowance_exceeded",
              "obstacle_allowance_exceeded", "samples")
TUBE = {name: k for k, name in enumerate(TUBE_NAMES)}


def horizontal_vertical(vectors):
    """``(N, 2)`` horizontal norms and vertical magnitudes of ``(N, 3)`` vectors."""
    return np.column_stack([np.hypot(vectors[:, 0], vectors[:, 1]), np.abs(vectors[:, 2])])


def feedback_acceleration(estimate, reference, gains):
    """``(N, 3)`` the SE(3) controller's feedback ``-kp (p^ - r) - kv (v^ - r')`` of estimated
    states ``(N, 12)`` and reference jets ``(N, 5, 3)``, ControllerGains ``gains``."""
    return (-np.asarray(gains.kp) * (estimate[:, POSITION] - reference[:, 0])
            - np.asarray(gains.kv) * (estimate[:, VELOCITY] - reference[:, 1]))


class TubeMonitor(LeafSystem):
    """The tube's assumptions and the tracking error, measured every control ``period``.

    .. pydrake_system::

        name: TubeMonitor
        input_ports:
        - state
        - estimated_state
        - flat_reference
        - cooperative (optional)
        output_ports:
        - tube

    ``state``, ``estimated_state`` (12 N each, Drake QuadrotorPlant layout, world frame, m and
    m/s) and ``flat_reference`` (20 N, ``(N, 5, 4)`` flat outputs, world, derivative order
    0..4). ``tube`` (14): TUBE_NAMES -- the peaks so far of the disturbance and of its average
    over ``safety.tube.WINDOW`` (m/s^2), of the estimate's error (m; whole, and less the
    swarm's mean), horizontal and vertical, of the tracking error (m), then the (tick, quad)
    samples past a disturbance bound (either), past the
    estimate's bound (to obstacles), past the pair and obstacle allowances, and the samples.
    Quads that fail (``exempt`` ``(quad, time)`` pairs, or ``cooperative`` 0) are left out.

    Args:
        num_quads: N.
        gains: the ControllerGains the controller uses.
        period: s, the control period.
        tube: the ``safety.tube.Tube`` the layer assumed.
        allowances: ``(pair, obstacle)`` m: how far a flown quad may be from its reference
            before two could touch or one could touch an obstacle.
        exempt: ``(quad, time)`` pairs of quads meant to fail.
    """

    def __init__(self, num_quads, gains, period, tube, allowances, exempt=()):
        super().__init__()
        self.num_quads = n = check_num_quads(num_quads, "TubeMonitor")
        self.period = check_positive(period, "TubeMonitor period")
        self.gains, self.tube, self.allowances = gains, tube, tuple(float(a) for a in allowances)
        self.exempt = [(int(quad), float(time)) for quad, time in exempt]
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE * n)
        self._estimate_port = self.DeclareVectorInputPort("estimated_state", STATE_SIZE * n)
        self._reference_port = self.DeclareVectorInputPort("flat_reference", JET_SIZE * FLAT_OUTPUTS * n)
        self._cooperative_port = self.DeclareVectorInputPort("cooperative", n)
        # The previous tick: [valid, velocity error (N, 3), feedback (N, 3)]; the disturbances
        # of the last WINDOW (a ring of (W, N, 3), the count written so far first).
        self._previous_index = self.DeclareDiscreteState(1 + 6 * n)
        self.window = max(1, int(round(WINDOW / self.period)))
        self._ring_index = self.DeclareDiscreteState(1 + self.window * 3 * n)
        self._tube_index = self.DeclareDiscreteState(len(TUBE_NAMES))
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self._tube_port = self.DeclareStateOutputPort("tube", self._tube_index)

    def get_state_input_port(self):
        return self._state_port

    def get_estimated_state_input_port(self):
        return self._estimate_port

    def get_flat_reference_input_port(self):
        return self._reference_port

    def get_cooperative_input_port(self):
        return self._cooperative_port

    def get_tube_output_port(self):
        return self._tube_port

    def _flying(self, context):
        flying = np.ones(self.num_quads, bool)
        t = context.get_time()
        for quad, time in self.exempt:
            flying[quad] &= t < time
        if self._cooperative_port.HasValue(context):
            flying &= self._cooperative_port.Eval(context) > 0.5
        return flying

    def _update(self, context, discrete_state):
        n = self.num_quads
        state = self._state_port.Eval(context).reshape(n, STATE_SIZE)
        estimate = self._estimate_port.Eval(context).reshape(n, STATE_SIZE)
        reference = self._reference_port.Eval(context).reshape(n, JET_SIZE, FLAT_OUTPUTS)[:, :, :3]
        flying = self._flying(context)
        previous = context.get_discrete_state(self._previous_index).get_value()
        velocity_error = state[:, VELOCITY] - reference[:, 1]
        feedback = feedback_acceleration(estimate, reference, self.gains)
        tube = context.get_discrete_state(self._tube_index).get_value().copy()
        if previous[0] > 0:
            old_error, old_feedback = previous[1:1 + 3 * n].reshape(n, 3), previous[1 + 3 * n:].reshape(n, 3)
            disturbance = (velocity_error - old_error) / self.period - old_feedback
            ring = context.get_discrete_state(self._ring_index).get_value().copy()
            count, samples = int(ring[0]), ring[1:].reshape(self.window, n, 3)
            samples[count % self.window] = disturbance
            ring[0] = count + 1
            discrete_state.get_mutable_vector(self._ring_index).set_value(ring)
            if flying.any():
                peak = horizontal_vertical(disturbance)[flying]
                over = peak > np.array(self.tube.disturbance["peak"]) + 1e-9
                tube[0:2] = np.maximum(tube[0:2], peak.max(axis=0))
                if count + 1 >= self.window:
                    mean = horizontal_vertical(samples.mean(axis=0))[flying]
                    tube[2:4] = np.maximum(tube[2:4], mean.max(axis=0))
                    over |= mean > np.array(self.tube.disturbance["mean"]) + 1e-9
                tube[TUBE["disturbance_exceeded"]] += int(np.any(over, axis=1).sum())
        if flying.any():
            wrong = estimate[:, POSITION] - state[:, POSITION]
            whole = horizontal_vertical(wrong)[flying]
            own = horizontal_vertical(wrong - wrong[flying].mean(axis=0))[flying]
            tube[4:6] = np.maximum(tube[4:6], whole.max(axis=0))
            tube[6:8] = np.maximum(tube[6:8], own.max(axis=0))
            tube[TUBE["estimate_exceeded"]] += int(np.any(whole > np.array(self.tube.estimate["obstacle"]) + 1e-9,
                                                          axis=1).sum())
            error = np.linalg.norm(state[:, POSITION] - reference[:, 0], axis=1)[flying]
            tube[TUBE["tracking_error"]] = max(tube[TUBE["tracking_error"]], float(error.max()))
            tube[TUBE["pair_allowance_exceeded"]] += int((error > self.allowances[0]).sum())
            tube[TUBE["obstacle_allowance_exceeded"]] += int((error > self.allowances[1]).sum())
            tube[TUBE["samples"]] += int(flying.sum())
        discrete_state.get_mutable_vector(self._tube_index).set_value(tube)
        discrete_state.get_mutable_vector(self._previous_index).set_value(
            np.concatenate([[1.0], velocity_error.reshape(-1), feedback.reshape(-1)]))


def tube_report(values, tube, allowances):
    """The ``tube`` section of a run's summary from the TubeMonitor's output ``values``, the
    ``Tube`` and the ``(pair, obstacle)`` allowances (m): the bounds assumed, the peaks
    measured, the samples past each bound and ``held`` -- whether the run stayed within every
    assumption and allowance (the guarantee covers it)."""
    v = dict(zip(TUBE_NAMES, (float(x) for x in values)))
    exceeded = {name: int(v[f"{name}_exceeded"]) for name in ("disturbance", "estimate", "pair_allowance",
                                                                "obstacle_allowance")}
    return {
        "pair": tube.pair, "obstacle": tube.obstacle, "terms": dict(tube.terms),
        "separation": tube.separation, "margin": tube.margin,
        "allowances": {"pair": allowances[0], "obstacle": allowances[1]},
        "disturbance_bound": {name: list(value) for name, value in tube.disturbance.items()},
        "estimate_bound": {name: list(value) for name, value in tube.estimate.items()},
        "peak_disturbance": [v["disturbance_horizontal"], v["disturbance_vertical"]],
        "peak_mean_disturbance": [v["mean_disturbance_horizontal"], v["mean_disturbance_vertical"]],
        "peak_estimate_error": [v["estimate_error_horizontal"], v["estimate_error_vertical"]],
        "peak_own_estimate_error": [v["own_estimate_error_horizontal"], v["own_estimate_error_vertical"]],
        "peak_tracking_error": v["tracking_error"],
        "exceeded": exceeded, "samples": int(v["samples"]),
        "held": not any(exceeded.values()),
    }


def _pair(values):
    return " / ".join(f"{v:g}" for v in values)


def describe_report(report):
    """``(line, warning or None)`` on a run's tube: its peak tracking error against the
    allowances and the peak disturbance against its bound; the warning names what went past
    its bound."""
    line = (f"tracking tube: peak error {report['peak_tracking_error'] * 100:.1f} cm against allowances of "
            f"{report['allowances']['pair'] * 100:.1f} cm between quads, {report['allowances']['obstacle'] * 100:.1f} "
            f"cm to obstacles; disturbance (horizontal / vertical) peak {report['peak_disturbance'][0]:.2f} / "
            f"{report['peak_disturbance'][1]:.2f} m/s^2 of {_pair(report['disturbance_bound']['peak'])}, 0.25 s "
            f"mean {report['peak_mean_disturbance'][0]:.2f} / {report['peak_mean_disturbance'][1]:.2f} of "
            f"{_pair(report['disturbance_bound']['mean'])}")
    past = [f"{name.replace('_', ' ')} {count}" for name, count in report["exceeded"].items() if count]
    warning = None
    if past:
        warning = (f"warning: samples past the tracking tube's bounds ({', '.join(past)} of {report['samples']}): "
                   f"the safety guarantee does not cover this run")
    return line, warning
