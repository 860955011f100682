"""How the swarm is drawn: the representation chosen by swarm size, and the rates that keep
the live page and the replay file within their budgets (scenario keys ``visualization.*``).

What a browser can take (measured in headless Chromium with software rendering on a 2-core
machine; ``benchmarks/bench_live_view.py``): the page renders about 15 frames per second at
most; it handles websocket messages only between frames; every Meshcat object it holds slows
every frame; and Drake's server queues messages without bound for a page that falls behind
(the view then lags further and further). One Meshcat object per quad therefore does not
scale (the page needed 70-90 s to become interactive at 200 quads), one point cloud does
(about 1-2 s up to 5000 quads). So:

* ``full`` (up to ``full_geometry_max`` quads): every quad in full geometry (body, arms,
  rotors, nose), one ``SetTransform`` per quad per frame;
* ``cloud``: one point cloud for the swarm in the VRB frame, whose parent path is posed once
  per frame and which is re-sent only when the formation's shape changed by more than
  ``shape_tolerance`` (a rigid formation costs one message per frame); a few highlighted
  quads in full geometry.

Both draw the formation edges as ONE line-segments object in the VRB frame, re-sent like the
cloud. The live stream keeps within ``live_messages_per_s`` and ``live_mb_per_s`` (wall-clock
rate limits: poses at a rate derived from the message budget, shapes through byte buckets),
so the page keeps up and the server's queue stays short. The replay (``Meshcat.StaticHtml``)
animates only transforms and properties: quads and the VRB frame are keyed at a rate derived
from ``replay_mb_per_s`` (the page interpolates between keys), and the cloud and the edges
are snapshots ("chunks") shown one at a time through the animated ``visible`` property, taken
only when the shape changed and only as the byte budget allows -- so a replay stays within
``replay_mb_per_s`` per simulated second (plus the viewer's fixed 2.3 MB) at any size.
"""

import dataclasses
import math

from drake_vrb.math.checks import check_non_negative, check_positive

FULL, CLOUD = "full", "cloud"
REPRESENTATIONS = ("auto", FULL, CLOUD)

# Wire sizes (measured with pydrake 1.51's packed messages): a point cloud or a set of line
# segments costs 24 bytes per point or segment (float32 xyz + rgb, or two float32 points) plus
# about 800 bytes; a transform message about 190 bytes. In a StaticHtml replay an object is
# base64 text (4/3 of its bytes) and a transform key costs about 140 bytes.
BYTES_PER_ITEM = 24
OBJECT_OVERHEAD = 800
HTML_EXPANSION = 4.0 / 3.0
REPLAY_KEY_BYTES = 140
REPLAY_FIXED_BYTES = 2.3e6  # the viewer's JavaScript, inlined in every replay

MAX_SHAPE_RATE = 8.0  # Hz: cloud and edge updates (live and replay snapshots)
FEEDBACK_RATE = 8.0  # Hz: velocity arrows, requested formation, low-margin marks
RESERVED_MESSAGES = 40.0  # per second, for shapes, feedback and labels besides the poses
CLOUD_SHARE = 2.0 / 3.0  # of the shape byte budget when edges are drawn too


@dataclasses.dataclass
class VisualizationConfig:
    """Meshcat drawing and the replay (docs/scenarios.md, section Visualization).

    ``period`` (s) between publishes; ``edges``: draw the formation's neighbour edges;
    ``trails``: the flown path of the quads drawn in full geometry; ``representation``:
    ``auto`` (``full`` up to ``full_geometry_max`` quads, else ``cloud``), ``full`` or
    ``cloud``; ``highlight``: quads always drawn in full geometry in the cloud view (empty:
    the ``highlight_count`` quads with the lowest safety margin, re-chosen every second);
    ``shape_tolerance`` (m, 0 = a quarter of the arm length, at least 2 cm; 1 cm for the full
    view): how far a quad must move relative to the VRB before the cloud and edges are
    re-sent; budgets ``live_messages_per_s``, ``live_mb_per_s`` (wall clock) and
    ``replay_mb_per_s`` (per simulated second); ``low_margin`` (m): quads whose safety margin
    is below this are marked.
    """

    period: float = 1.0 / 32.0
    edges: bool = True
    trails: bool = False
    representation: str = "auto"
    full_geometry_max: int = 10
    highlight: list[int] = dataclasses.field(default_factory=list)
    highlight_count: int = 2
    shape_tolerance: float = 0.0
    live_messages_per_s: float = 300.0
    live_mb_per_s: float = 1.0
    replay_mb_per_s: float = 2.0
    low_margin: float = 0.25

    def __post_init__(self):
        check_positive(self.period, "period")
        if self.representation not in REPRESENTATIONS:
            raise ValueError(f"representation: expected one of {list(REPRESENTATIONS)}, "
                             f"got {self.representation!r}")
        for name in ("full_geometry_max", "highlight_count"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name}: expected an integer >= 0, got {value!r}")
        check_non_negative(self.shape_tolerance, "shape_tolerance")
        check_non_negative(self.low_margin, "low_margin")
        check_positive(self.live_mb_per_s, "live_mb_per_s")
        check_positive(self.replay_mb_per_s, "replay_mb_per_s")
        if not self.live_messages_per_s > RESERVED_MESSAGES:
            raise ValueError(f"live_messages_per_s: expected more than {RESERVED_MESSAGES:g} "
                             f"(reserved for shapes, feedback and labels), got {self.live_messages_per_s!r}")

    def check_quads(self, num_quads):
        """ValueError (naming the key) unless every ``highlight`` index is a quad."""
        bad = [i for i in self.highlight if not 0 <= i < num_quads]
        if bad:
            raise ValueError(f"highlight: quad indices must be in [0, {num_quads - 1}], got {bad}")


def object_bytes(count):
    """Bytes on the wire of a point cloud of ``count`` points (or ``count`` line segments)."""
    return BYTES_PER_ITEM * count + OBJECT_OVERHEAD


def _every(publish_rate, allowed_rate):
    """Publishes per update so that updates come at most at ``allowed_rate``."""
    return max(1, math.ceil(publish_rate / allowed_rate - 1e-9))


@dataclasses.dataclass(frozen=True)
class ViewPlan:
    """The representation and the rates of one visualizer (see :func:`choose_view`).

    ``*_every``: publishes between updates of that kind (poses, shapes, feedback), live and in
    the replay; ``*_bytes_per_s``: byte budgets of the cloud and edge updates (live per wall
    second, replay per simulated second, both as HTML bytes for the replay).
    """

    representation: str
    num_quads: int
    num_edges: int
    period: float
    live_pose_every: int
    replay_pose_every: int
    shape_every: int
    feedback_every: int
    shape_tolerance: float
    highlight: tuple
    highlight_count: int
    live_cloud_bytes_per_s: float
    live_edge_bytes_per_s: float
    replay_cloud_bytes_per_s: float
    replay_edge_bytes_per_s: float
    replay_pose_bytes_per_s: float
    config: VisualizationConfig

    @property
    def full(self):
        return self.representation == FULL

    @property
    def num_highlighted(self):
        return 0 if self.full else (len(self.highlight) or min(self.highlight_count, self.num_quads))

    def rate(self, every):
        """Hz of an update that comes every ``every`` publishes."""
        return 1.0 / (self.period * every)

    def describe(self):
        """One paragraph for the console: what is drawn, how often, within which budgets."""
        n, pose = self.num_quads, self.rate(self.live_pose_every)
        limit = self.config.full_geometry_max
        why = ("set by visualization.representation" if self.config.representation != "auto" else
               f"{n} {'<=' if self.full else '>'} visualization.full_geometry_max = {limit}")
        if self.full:
            text = f"view ({why}): {n} quads in full geometry, posed at {pose:.3g} Hz"
        else:
            chosen = (f"quads {list(self.highlight)}" if self.highlight else
                      f"the {self.num_highlighted} quads with the lowest safety margin")
            text = (f"view ({why}): {n} quads as one point cloud in the VRB frame (posed at {pose:.3g} Hz), "
                    f"re-sent when a quad moves more than {100 * self.shape_tolerance:.3g} cm "
                    f"relative to it, at most {self.rate(self.shape_every):.3g} Hz and "
                    f"{self.live_cloud_bytes_per_s / 1e6:.2g} MB/s; "
                    + (f"{chosen} in full geometry" if self.num_highlighted else "no quad in full geometry"))
        if self.num_edges:
            text += (f"; formation edges (up to {self.num_edges}) as one line-segments object, "
                     f"at most {self.live_edge_bytes_per_s / 1e6:.2g} MB/s")
        replay = self.config.replay_mb_per_s
        text += (f". Replay: poses keyed at {self.rate(self.replay_pose_every):.3g} Hz and "
                 f"interpolated, shape snapshots at most {self.rate(self.shape_every):.3g} Hz, "
                 f"within {replay:g} MB per simulated second")
        return text + "."


def choose_view(config, num_quads, num_edges=0, arm_length=0.15):
    """The :class:`ViewPlan` for ``num_quads`` quads (formations with up to ``num_edges``
    edges, 0 = no edges drawn) under ``config`` (a :class:`VisualizationConfig`)."""
    config.check_quads(num_quads)
    representation = config.representation
    if representation == "auto":
        representation = FULL if num_quads <= config.full_geometry_max else CLOUD
    full = representation == FULL
    publish_rate = 1.0 / config.period
    highlighted = 0 if full else (len(config.highlight) or min(config.highlight_count, num_quads))
    posed = num_quads if full else highlighted
    # Live poses: one message per posed quad plus the VRB frame, within the message budget.
    live_pose_every = _every(publish_rate, (config.live_messages_per_s - RESERVED_MESSAGES) / (posed + 1))
    # Replay poses may take half of the replay budget (a large swarm forced into full geometry
    # is keyed at a few Hz and interpolated).
    replay_budget = config.replay_mb_per_s * 1e6
    replay_pose_every = _every(publish_rate, 0.5 * replay_budget / ((posed + 1) * REPLAY_KEY_BYTES))
    replay_pose_bytes = (posed + 1) * REPLAY_KEY_BYTES * publish_rate / replay_pose_every
    shape_every = live_pose_every if full else _every(publish_rate, MAX_SHAPE_RATE)
    cloud_share = 0.0 if full else (CLOUD_SHARE if num_edges else 1.0)
    live_budget = config.live_mb_per_s * 1e6
    shapes_budget = max(replay_budget - replay_pose_bytes, 0.25 * replay_budget)
    tolerance = config.shape_tolerance or (0.01 if full else max(0.02, 0.25 * arm_length))
    return ViewPlan(
        representation=representation, num_quads=num_quads, num_edges=int(num_edges),
        period=config.period, live_pose_every=live_pose_every, replay_pose_every=replay_pose_every,
        shape_every=shape_every, feedback_every=_every(publish_rate, FEEDBACK_RATE),
        shape_tolerance=tolerance, highlight=tuple(config.highlight),
        highlight_count=config.highlight_count,
        live_cloud_bytes_per_s=cloud_share * live_budget,
        live_edge_bytes_per_s=(1.0 - cloud_share) * live_budget,
        replay_cloud_bytes_per_s=cloud_share * shapes_budget,
        replay_edge_bytes_per_s=(1.0 - cloud_share) * shapes_budget,
        replay_pose_bytes_per_s=replay_pose_bytes, config=config)
