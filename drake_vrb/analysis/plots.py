"""Figures of ``drake-vrb analyze`` (matplotlib, written as PNG)."""

import numpy as np

from drake_vrb.analysis.flight_core import loop_quality
from drake_vrb.analysis.modes import FAMILY_NAMES

COLOURS = {"VRB": "tab:blue", "stick filter": "tab:gray", "formation": "tab:green", "translation": "tab:orange",
           "attitude": "tab:red"}


def _figure(rows, columns, size):
    import matplotlib  # noqa: PLC0415 -- pyplot picks a backend on import

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    return plt, *plt.subplots(rows, columns, figsize=size, squeeze=False)


def plot_modes(path, modes, period):
    plt, fig, axes = _figure(1, 2, (12, 5))
    for family in sorted({m.family for m in modes}):
        chosen = [m for m in modes if m.family == family]
        lam = np.array([m.lam for m in chosen if np.isfinite(m.lam.real)])
        z = np.array([m.z for m in chosen])
        label = FAMILY_NAMES.get(family, family)
        axes[0, 0].scatter(lam.real, lam.imag, s=18, color=COLOURS.get(family), label=label)
        axes[0, 1].scatter(z.real, z.imag, s=18, color=COLOURS.get(family), label=label)
    axes[0, 0].set_xscale("symlog", linthresh=1.0)
    axes[0, 0].axvline(0.0, color="k", lw=0.8)
    axes[0, 0].set(xlabel="Re lambda (1/s)", ylabel="Im lambda (rad/s)",
                   title="modes, continuous equivalent lambda = log(z) / H")
    circle = np.exp(1j * np.linspace(0, 2 * np.pi, 400))
    axes[0, 1].plot(circle.real, circle.imag, "k", lw=0.8)
    axes[0, 1].set(xlabel="Re z", ylabel="Im z", title=f"one-period map (H = {period * 1e3:.3g} ms)", aspect="equal")
    axes[0, 0].legend(fontsize=8)
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_operator(path, omegas, bode, report):
    axes_names = list(report)
    plt, fig, axes = _figure(2, len(axes_names), (4 * len(axes_names), 6.5))
    hz = omegas / (2 * np.pi)
    for column, axis in enumerate(axes_names):
        for (name, stage), gains in bode.items():
            if name != axis:
                continue
            magnitude = np.abs(gains)
            axes[0, column].semilogx(hz, 20 * np.log10(np.maximum(magnitude / magnitude[0], 1e-12)), label=stage)
            axes[1, column].semilogx(hz, np.degrees(np.unwrap(np.angle(gains))), label=stage)
        axes[0, column].axhline(-3.0, color="k", lw=0.6, ls=":")
        axes[0, column].set(title=f"stick {axis} -> {report[axis]['commands']}", ylabel="gain / DC gain (dB)",
                            ylim=(-60, 5))
        axes[1, column].set(xlabel="Hz", ylabel="phase (deg)", ylim=(-720, 10))
        axes[0, column].legend(fontsize=8)
    for ax in axes.ravel():
        ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_disturbances(path, omegas, bode, report):
    plt, fig, axes = _figure(1, 2, (12, 4.5))
    hz = omegas / (2 * np.pi)
    for (name, k), gains in bode.items():
        ax = axes[0, 0 if name == "external_force" else 1]
        entry = report[f"{name} on quad {k}"]
        ax.loglog(hz, gains, label=f"quad {k} itself (others: peak {entry['largest_other_peak']:.2g})")
    axes[0, 0].set(title="force on a quad -> its position (largest singular value)", xlabel="Hz", ylabel="m/N")
    axes[0, 1].set(title="field-flow disturbance on a quad -> its position", xlabel="Hz", ylabel="m per m/s")
    for ax in axes.ravel():
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_margins(path, loop, report, control_period):
    A, B, K = loop
    plt, fig, axes = _figure(1, 2, (12, 4.5))
    periods = np.geomspace(control_period / 8, max(4 * report["period_stable"], 2 * control_period), 80)
    delays = np.linspace(0.0, max(2 * report["delay_stable"], 4 * control_period), 80)
    for ax, xs, label, quality in ((axes[0, 0], periods, "control period (ms)", lambda h: loop_quality(A, B, K, h)),
                                   (axes[0, 1], delays, f"latency at {control_period * 1e3:.3g} ms period (ms)",
                                    lambda d: loop_quality(A, B, K, control_period, d))):
        values = np.array([quality(x) for x in xs])
        ax.plot(xs * 1e3, values[:, 0], label="spectral radius")
        ax.plot(xs * 1e3, values[:, 1], label="least damping")
        ax.axhline(1.0, color="k", lw=0.6, ls=":")
        ax.axhline(report["min_damping"], color="tab:red", lw=0.6, ls=":")
        ax.set(xlabel=label, ylim=(-0.2, 1.6))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0, 0].axvline(control_period * 1e3, color="tab:green", lw=0.8)
    axes[0, 0].set_title(f"sampled flight core: stable to {report['period_stable'] * 1e3:.3g} ms, "
                         f"damped to {report['period_damped'] * 1e3:.3g} ms")
    axes[0, 1].set_title(f"latency: stable to {report['delay_stable'] * 1e3:.3g} ms, "
                         f"damped to {report['delay_damped'] * 1e3:.3g} ms")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_packed(path, rows):
    plt, fig, axes = _figure(1, 2, (12, 4.5))
    for shape, marker in (("line", "o"), ("lattice", "s")):
        for spacing in sorted({r["spacing"] for r in rows}):
            chosen = [r for r in rows if r["shape"] == shape and r["spacing"] == spacing and r.get("settles")]
            n = [r["num_quads"] for r in chosen]
            label = f"{shape}, {spacing:g} m"
            axes[0, 0].plot(n, [r["spectral_radius"] for r in chosen], marker=marker, label=label)
            stable = [r for r in chosen if r.get("stable")]
            ratio = [r["largest_other_gain"] / r["self_gain"] for r in stable]
            axes[0, 1].plot([r["num_quads"] for r in stable], ratio, marker=marker, label=label)
    axes[0, 0].axhline(1.0, color="k", lw=0.6, ls=":")
    axes[0, 0].set(xscale="log", xlabel="quads N", ylabel="spectral radius of the field chains",
                   title="packed inside V3's cut-off: above 1 the formation buckles")
    axes[0, 1].set(xscale="log", xlabel="quads N", ylabel="largest gain to another quad / own gain",
                   title="spread of a flow disturbance at quad 0 (stable cases)")
    sizes = sorted({r["num_quads"] for r in rows})
    for ax in axes.ravel():
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
        ax.set_xticks(sizes, [str(n) for n in sizes], minor=False)
        ax.minorticks_off()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
