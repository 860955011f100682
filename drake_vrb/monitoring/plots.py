"""Plots of a logged swarm run (matplotlib figures drawn without pyplot, written as PNG files,
so no GUI backend is ever involved).

All functions take the arrays of ``log.npz`` (see ``drake_vrb.monitoring.log``): ``t`` (T,),
``positions`` and ``reference_positions`` (T, N, 3) world [m], ``obstacles`` (K, 3) rows
[x, y, radius], ``quad_radius`` [m].
"""

import numpy as np
from matplotlib import colormaps
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from drake_vrb.monitoring.clearance import min_pairwise_separation, obstacle_surface_distances
from drake_vrb.safety.filter import STATUS


def new_figure(figsize, rows=1, cols=1, **kwargs):
    """A pyplot-free matplotlib ``Figure`` and its axes (``Figure.subplots``)."""
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(rows, cols, **kwargs)


def _finish(fig, ax, path, title, ylabel, legend=True):
    """Common axes dressing of the time plots, then write the PNG and close the figure."""
    ax.set_xlabel("time [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    if legend:
        ax.legend(loc="best", framealpha=0.9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


MAX_OBSTACLE_CURVES = 10  # beyond, the plot shows each quad's distance to its nearest obstacle


def plot_obstacle_distances(t, positions, obstacles, quad_radius, path):
    """The paper's Fig. 7 panel: every quad's centre distance to each obstacle surface over time
    (to the nearest one, with more than MAX_OBSTACLE_CURVES obstacles), with the collision line
    at ``quad_radius`` (a curve below it is a collision)."""
    obstacles = np.asarray(obstacles).reshape(-1, 3)
    fig, ax = new_figure((8, 4))
    if len(obstacles):
        distances = obstacle_surface_distances(positions, obstacles)  # (T, N, K)
        labels = [f"obstacle {k + 1}" for k in range(len(obstacles))]
        if len(obstacles) > MAX_OBSTACLE_CURVES:  # one set of curves per obstacle would drown the plot
            distances, labels = distances.min(axis=2, keepdims=True), ["nearest obstacle"]
        colours = colormaps["tab10"](np.arange(len(labels)) % 10)
        for k, label in enumerate(labels):
            # One LineCollection per obstacle: N curves without N Line2D artists.
            curves = np.stack(np.broadcast_arrays(t[None, :], distances[:, :, k].T), axis=-1)
            ax.add_collection(LineCollection(curves, colors=[colours[k]], linewidths=0.5, alpha=0.5))
            ax.plot([], [], color=colours[k], label=label)
        ax.set_xlim(t[0], t[-1] if t[-1] > t[0] else t[0] + 1.0)
        ax.axhline(quad_radius, color="k", lw=2, label="collision line")
        # Show the near range, where collisions would be; far quads leave the top.
        top = max(4 * quad_radius, min(10.0, float(np.percentile(distances.min(axis=2), 25)) * 2))
        ax.set_ylim(min(0.0, float(distances.min()) - 0.1), top)
    else:
        ax.text(0.5, 0.5, "no obstacles", transform=ax.transAxes, ha="center")
    _finish(fig, ax, path, "Distance of every quadrotor to each obstacle",
            "distance to obstacle surface [m]", legend=len(obstacles) > 0)


def plot_min_separation(t, separation_series, quad_radius, path, safety_diameter=None):
    """Minimum centre-to-centre distance between any two quads over time."""
    fig, ax = new_figure((8, 3.5))
    ax.plot(t, separation_series, lw=1.2, label="min separation")
    ax.axhline(2 * quad_radius, color="k", lw=2, label="collision (2 x quad radius)")
    if safety_diameter:
        ax.axhline(safety_diameter, color="tab:orange", ls="--", label="safety diameter")
    ax.set_ylim(bottom=0)
    _finish(fig, ax, path, "Minimum separation between quadrotors", "distance [m]")


def plot_safety(t, status, reference_positions, obstacles, limits, path):
    """The safety layer's activity and the references' margins over time: quads sliding and
    braking, the largest correction and the VRB speed scale, and the smallest pair distance
    (in the separation metric) and cylinder distance of the references minus the guarantee's D
    and margin (never below 0). ``status`` (T, 13) STATUS_NAMES; ``limits`` (5,) [D, margin,
    metric diagonal]."""
    separation, margin, metric = float(limits[0]), float(limits[1]), np.asarray(limits[2:5])
    fig, axes = new_figure((8, 7), 3, 1, sharex=True)
    axes[0].step(t, status[:, STATUS["sliding"]], where="post", lw=1.0, label="quads sliding")
    axes[0].step(t, status[:, STATUS["braking"]], where="post", lw=1.0, label="quads braking fully")
    axes[0].set_ylabel("quads")
    axes[0].legend(loc="upper right", framealpha=0.9)
    axes[1].plot(t, status[:, STATUS["deviation"]], lw=1.0, label="largest correction [m]")
    axes[1].plot(t, status[:, STATUS["speed_scale"]], lw=1.0, label="VRB speed scale")
    axes[1].set_ylabel("m / scale")
    axes[1].legend(loc="upper right", framealpha=0.9)
    scaled = reference_positions * metric
    pair = np.array([min_pairwise_separation(p)[0] for p in scaled]) - separation
    lowest = 0.0
    if np.isfinite(pair).any():  # (a single quad has no pairs)
        axes[2].plot(t, pair, lw=1.0, label="pairs: distance - D")
        lowest = min(lowest, float(pair.min()))
    if len(obstacles):
        surface = obstacle_surface_distances(reference_positions, obstacles).min(axis=(1, 2)) - margin
        axes[2].plot(t, surface, lw=1.0, label="cylinders: distance - margin")
        lowest = min(lowest, float(surface.min()))
    axes[2].axhline(0.0, color="k", lw=1.5, label="the guarantee")
    axes[2].set_ylim(bottom=lowest - 0.05, top=3.0)
    axes[0].set_title("Safety layer: activity and the references' margins")
    for ax in axes[:2]:
        ax.grid(alpha=0.3)
    _finish(fig, axes[2], path, "", "reference margin [m]")


def plot_tracking_error(t, positions, reference_positions, path):
    """Per-quad position tracking error |p - p_ref| over time: median, max and 95 % band."""
    error = np.linalg.norm(positions - reference_positions, axis=-1)  # (T, N)
    fig, ax = new_figure((8, 3.5))
    ax.fill_between(t, np.percentile(error, 5, axis=1), np.percentile(error, 95, axis=1),
                    alpha=0.3, label="5-95 % of quads")
    ax.plot(t, np.median(error, axis=1), lw=1.2, label="median")
    ax.plot(t, error.max(axis=1), lw=1.0, color="tab:red", label="max")
    _finish(fig, ax, path, "Position tracking error", "tracking error [m]")


def plot_top_view_montage(t, positions, obstacles, quad_radius, path, vrb_position=None,
                          edges_at=None, num_panels=6):
    """Top views of the swarm at ``num_panels`` evenly spaced times, with the obstacles.

    ``edges_at(k)`` optionally returns the (E, 2) neighbour edges to draw at log sample k.
    """
    obstacles = np.asarray(obstacles).reshape(-1, 3)
    samples = np.linspace(0, len(t) - 1, num_panels).round().astype(int)
    xy = positions[..., :2].reshape(-1, 2)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    if len(obstacles):
        lo = np.minimum(lo, (obstacles[:, :2] - obstacles[:, 2:]).min(axis=0))
        hi = np.maximum(hi, (obstacles[:, :2] + obstacles[:, 2:]).max(axis=0))
    pad = 0.05 * max(hi - lo) + quad_radius
    cols = 3
    rows = int(np.ceil(num_panels / cols))
    fig, axes = new_figure((4.2 * cols, 4.0 * rows), rows, cols, squeeze=False)
    colours = colormaps["turbo"](np.linspace(0, 1, positions.shape[1]))
    for ax, k in zip(axes.flat, samples):
        for x, y, r in obstacles:
            ax.add_patch(Circle((x, y), r, color="k", alpha=0.8))
        if edges_at is not None:
            edges = np.asarray(edges_at(k), dtype=int).reshape(-1, 2)
            ax.add_collection(LineCollection(positions[k][edges][:, :, :2], colors="m", linewidths=0.6))
        ax.scatter(positions[k, :, 0], positions[k, :, 1], s=6, c=colours, zorder=3)
        if vrb_position is not None:
            ax.plot(vrb_position[:k + 1, 0], vrb_position[:k + 1, 1], color="tab:orange", lw=1)
        ax.set_title(f"t = {t[k]:.1f} s")
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_aspect("equal")
        ax.grid(alpha=0.2)
    for ax in list(axes.flat)[len(samples):]:
        ax.axis("off")
    fig.suptitle("Top view (x east, y north); orange: VRB path")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def plot_single_quad_tracking(t, positions, reference_positions, path):
    """Reference (dashed) vs actual (solid) x, y, z over time, and |p - p_ref| (m)."""
    error = np.linalg.norm(positions - reference_positions, axis=1)
    fig, (ax_pos, ax_err) = new_figure((8, 6), 2, 1, sharex=True,
                                       gridspec_kw=dict(height_ratios=[2, 1]))
    for k, (name, color) in enumerate(zip("xyz", ("tab:red", "tab:green", "tab:blue"))):
        ax_pos.plot(t, reference_positions[:, k], "--", color=color, lw=1.2, label=f"{name} reference")
        ax_pos.plot(t, positions[:, k], "-", color=color, lw=1.0, alpha=0.8, label=f"{name} actual")
    ax_pos.set_ylabel("position [m]")
    ax_pos.set_title("Single quad: minimum-snap reference vs flown trajectory")
    ax_pos.legend(ncol=3, fontsize=8, loc="upper right")
    ax_pos.grid(alpha=0.3)
    ax_err.plot(t, 1000.0 * error, color="k", lw=1.0)
    _finish(fig, ax_err, path, "", "|p - p_ref| [mm]", legend=False)
