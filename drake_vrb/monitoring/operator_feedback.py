"""What the pilot needs besides the swarm, in the same Meshcat view: per-quad safety margins
(which quads are marked), the quads drawn in full geometry in the cloud view, and the status
lines with their warnings (stale input, simulation behind real time).

pydrake 1.51's Meshcat has no text object, so the status lines are labels in its control
panel: buttons whose names are the text (clicking one does nothing), re-added when the text
changes (at most twice a second, each change one ``delete_control`` and one ``set_control``
message per line from the first changed one on, so the order stays fixed). Warnings also tint
the page's background red, which is visible with the control panel closed, and the
simulation time goes to ``Meshcat.SetSimulationTime``, so the page's own real-time-rate chart
shows the measured rate.
"""

import collections

import numpy as np
from scipy.spatial import cKDTree

from drake_vrb.geometry.queries import distance_matrix
from drake_vrb.monitoring.clearance import obstacle_surface_distances
from drake_vrb.monitoring.scene import Gate

LABEL_RATE = 2.0  # Hz: status lines are recomposed at most this often
REAL_TIME_WINDOW = 1.0  # s of wall clock over which the real-time factor is measured
BEHIND_FRACTION = 0.95  # below this fraction of the target rate the simulation is "behind"
# Drake's Meshcat page background (its index.html) and the warning tint; both set on the
# background's object (Meshcat's "<object>" path), as Drake's page does.
BACKGROUND_PATH = "/Background/<object>"
BACKGROUND = ([0.95, 0.95, 1.0], [0.32, 0.32, 0.35])
WARNING_BACKGROUND = ([1.0, 0.6, 0.55], [0.5, 0.05, 0.05])
OK, LOW, NONE = 0, 1, 2  # margin classes


def quad_margins(positions, obstacles, quad_radius, shapes=None):
    """``(N,)`` safety margin of each quad (m): the smaller of its body's clearance to the
    nearest obstacle or boundary surface (centre distance minus ``quad_radius``) and the gap
    between its body and the nearest other quad's (centre distance minus 2 ``quad_radius``).
    NaN for a quad whose position is not finite; +inf for a lone quad without obstacles.

    Args:
        positions: ``(N, 3)`` world (m).
        obstacles: ``(K, 3)`` rows ``[x, y, radius]`` (vertical cylinders).
        quad_radius: m.
        shapes: a ShapeTable of the other obstacles and the flight volume, or None.
    """
    positions = np.asarray(positions, dtype=float)
    margins = np.full(len(positions), np.inf)
    finite = np.all(np.isfinite(positions), axis=1)
    points = positions[finite]
    if len(obstacles) and len(points):
        margins[finite] = obstacle_surface_distances(points, obstacles).min(axis=1) - quad_radius
    if shapes is not None and len(shapes) and len(points):
        margins[finite] = np.minimum(margins[finite], distance_matrix(shapes, points).min(axis=1) - quad_radius)
    if len(points) >= 2:
        distances, _ = cKDTree(points).query(points, k=2)
        margins[finite] = np.minimum(margins[finite], distances[:, 1] - 2.0 * quad_radius)
    margins[~finite] = np.nan
    return margins


def margin_classes(margins, low_margin):
    """``(N,)`` int: ``NONE`` (2) below zero, ``LOW`` (1) below ``low_margin``, else ``OK``
    (0, also for NaN)."""
    classes = np.zeros(len(margins), dtype=np.int8)
    with np.errstate(invalid="ignore"):
        classes[margins < low_margin] = LOW
        classes[margins < 0.0] = NONE
    return classes


def lowest_margin_quads(margins, count):
    """Indices of the ``count`` quads with the smallest finite margins (ascending)."""
    order = np.argsort(np.where(np.isfinite(margins), margins, np.inf), kind="stable")
    return order[:count]


class StatusPanel:
    """Lines of text in Meshcat's control panel (module docstring)."""

    def __init__(self, meshcat):
        self.meshcat = meshcat
        self.shown = []
        self.updates = 0

    def show(self, lines):
        """Show ``lines`` (None entries are left out) in order; returns the messages sent."""
        wanted = [line for line in lines if line]
        if wanted == self.shown:
            return 0
        keep = 0
        while keep < min(len(wanted), len(self.shown)) and wanted[keep] == self.shown[keep]:
            keep += 1
        for label in self.shown[keep:]:
            self.meshcat.DeleteButton(label)
        for label in wanted[keep:]:
            self.meshcat.AddButton(label)
        sent = len(self.shown) - keep + len(wanted) - keep
        self.shown = wanted
        self.updates += 1
        return sent

    def clear(self):
        self.show([])


class RealTimeMeter:
    """Real-time factor over the last ``window`` seconds of wall clock."""

    def __init__(self, window=REAL_TIME_WINDOW):
        self.window = float(window)
        self.samples = collections.deque()

    def add(self, wall, sim):
        """Record a sample; returns the factor, or None until ``window`` has been covered."""
        samples = self.samples
        if samples and sim < samples[-1][1]:
            samples.clear()  # the simulation was reset
        samples.append((wall, sim))
        while len(samples) > 2 and wall - samples[1][0] >= self.window:
            samples.popleft()
        span = wall - samples[0][0]
        if span < self.window:
            return None
        return (sim - samples[0][1]) / span


def _quantized(value, step):
    return step * round(value / step)


class LiveStatus:
    """The status lines and the warning tint of the live view.

    Args:
        meshcat: the live Meshcat.
        formation_names: the library's names (formation index -> name).
        transformation_duration: s a transformation takes (None: unknown).
        low_margin: m, the margin below which quads are counted as low.
        view: one line describing the representation.
    """

    def __init__(self, meshcat, formation_names, transformation_duration, low_margin, view):
        self.meshcat = meshcat
        self.names = list(formation_names)
        self.duration = transformation_duration
        self.low_margin = float(low_margin)
        self.view = view
        self.panel = StatusPanel(meshcat)
        self.gate = Gate(1.0 / LABEL_RATE, 0.0)
        self.meter = RealTimeMeter()
        self.real_time_factor = None
        self.target_rate = 0.0
        self.warning = False
        self.tints = 0
        self._formation = None  # (index, previous index, time of the change)

    def _name(self, index):
        return self.names[index] if 0 <= index < len(self.names) else f"#{index}"

    def lines(self, frame):
        """The status lines of ``frame`` (a ``scene_writer.Frame``), None where there is none."""
        lines = [self.view, None, None, None, None, None, None]
        if frame.formation is not None:
            if self._formation is None or self._formation[0] != frame.formation:
                previous = None if self._formation is None else self._formation[0]
                self._formation = (frame.formation, previous, frame.time)
            index, previous, since = self._formation
            transforming = previous is not None and (self.duration is None or frame.time - since < self.duration)
            lines[1] = (f"Formation: {self._name(previous)} -> {self._name(index)}"
                        if transforming else f"Formation: {self._name(index)}")
            if frame.requested is not None and frame.requested != index:
                lines[2] = f"Requested: {self._name(frame.requested)} (pending)"
        if frame.input_status is not None:
            fresh, age, rejected = frame.input_status
            extra = f", {int(rejected)} rejected" if rejected else ""
            lines[3] = (f"Input: live{extra}" if fresh else
                        f"INPUT STALE {_quantized(age, 0.5):.1f} s: braking{extra}")
        margins = frame.margins
        finite = margins[np.isfinite(margins)]
        if len(finite):
            low = int(np.count_nonzero(finite < self.low_margin))
            smallest = _quantized(float(finite.min()), 0.05)
            lines[4] = (f"LOW MARGIN: {low} quads, min {smallest:.2f} m" if low else
                        f"Margin: min {smallest:.2f} m")
        rate = self.real_time_factor
        if rate is not None:
            behind = self.target_rate > 0 and rate < BEHIND_FRACTION * self.target_rate
            lines[5] = (f"BEHIND REAL TIME: {_quantized(rate, 0.05):.2f}x" if behind else
                        f"Real time: {_quantized(rate, 0.05):.2f}x")
        if frame.vrb_velocity is not None:
            text = f"VRB {_quantized(np.linalg.norm(frame.vrb_velocity), 0.1):.1f} m/s"
            if frame.command_velocity is not None:
                text += f", command {_quantized(np.linalg.norm(frame.command_velocity), 0.1):.1f} m/s"
            lines[6] = text
        return lines

    def update(self, frame, wall):
        """Feed one live frame at wall-clock time ``wall``; returns the messages sent."""
        self.meshcat.SetSimulationTime(frame.time)
        rate = self.meter.add(wall, frame.time)
        if rate is not None:
            self.real_time_factor = rate
        if not self.gate.ready(wall):
            return 0
        lines = self.lines(frame)
        sent = self.panel.show(lines)
        warning = bool((lines[3] and lines[3].startswith("INPUT STALE"))
                       or (lines[5] and lines[5].startswith("BEHIND")))
        if warning != self.warning:
            top, bottom = WARNING_BACKGROUND if warning else BACKGROUND
            self.meshcat.SetProperty(BACKGROUND_PATH, "top_color", top)
            self.meshcat.SetProperty(BACKGROUND_PATH, "bottom_color", bottom)
            self.warning = warning
            self.tints += 1
            sent += 2
        return sent
