"""Synthetic nominals for the safety layer's tests: constants for a tick, a filtered run of a
nominal sequence, smooth cruises and the C4 residual of a jet sequence."""

import math

import numpy as np

from drake_vrb.safety.braking import brake_design
from drake_vrb.safety.step import SafetyConstants, filter_step

PERIODS = (1.0 / 64.0, 1.0 / 128.0)
D, MARGIN = 0.6, 0.325
BOX = (6.87, 8.8, 5.9)


def constants(period, gamma=1.0):
    return SafetyConstants(brake=brake_design(8.0, period, 3.0), period=period, separation=D,
                           metric=np.array([1.0, 1.0, 1.0 / gamma]), margin=MARGIN,
                           accel_horizontal=BOX[0], accel_up=BOX[1], accel_down=BOX[2])


def run(nominal, obstacles, c, x0=None):
    """Filter a nominal sequence (T, N, 5, 3): (outputs, modes (T, N), stats per tick)."""
    outputs = np.empty_like(nominal)
    modes = np.zeros(nominal.shape[:2], dtype=int)
    x = nominal[0].copy() if x0 is None else x0
    outputs[0], memory, stats = x, None, []
    for k in range(1, len(nominal)):
        x, modes[k], tick, memory = filter_step(x, nominal[k - 1], nominal[k], obstacles, c, memory)
        outputs[k] = x
        stats.append(tick)
    return outputs, modes, stats


def sinusoid(t, amplitude, rate, phase):
    """(T, 5) jets of amplitude sin(rate t + phase)."""
    argument = rate * t[:, None] + phase + 0.5 * np.pi * np.arange(5)
    return amplitude * rate ** np.arange(5) * np.sin(argument)


def cruise(points, t, velocity):
    """(T, N, 5, 3) jets of ``points`` (N, 3) moving at ``velocity`` (3,) from a smooth start
    (speed ramps up as 1 - cos over the first 2 s, C-infinity after the ramp is held)."""
    jets = np.zeros((len(t), len(points), 5, 3))
    jets[:, :, 0] = points
    s = np.minimum(t, 2.0)
    ramp = np.stack([0.5 * (s - np.sin(np.pi * s / 2.0) * 2.0 / np.pi),
                     0.5 * (1 - np.cos(np.pi * s / 2.0)),
                     0.5 * (np.pi / 2.0) * np.sin(np.pi * s / 2.0) * (t < 2.0),
                     0.5 * (np.pi / 2.0) ** 2 * np.cos(np.pi * s / 2.0) * (t < 2.0),
                     -0.5 * (np.pi / 2.0) ** 3 * np.sin(np.pi * s / 2.0) * (t < 2.0)], axis=1)
    ramp[:, 0] += np.maximum(t - 2.0, 0.0)  # cruise after the ramp
    jets += ramp[:, None, :, None] * np.asarray(velocity, dtype=float)
    return jets


def grid(nx, ny, spacing, z=2.0):
    xs, ys = (np.arange(nx) - (nx - 1) / 2) * spacing, (np.arange(ny) - (ny - 1) / 2) * spacing
    return np.array([[x, y, z] for x in xs for y in ys])


def clearance(jets, obstacles):
    p = jets[:, :, 0, :2]
    return min((np.hypot(p[..., 0] - x, p[..., 1] - y) - r).min() for x, y, r in obstacles)


def taylor_residual(jets, period):
    """The largest implied crackle between consecutive ticks (m/s^5): the jets are one C4
    trajectory iff this stays O(crackle), a jump of 1 mm in position reads ~1e8 at 1/64 s."""
    a, b = jets[:-1], jets[1:]
    worst = 0.0
    for k in range(5):
        taylor = sum(a[:, :, m] * period ** (m - k) / math.factorial(m - k) for m in range(k, 5))
        worst = max(worst, float(np.abs(b[:, :, k] - taylor).max()) * math.factorial(5 - k) / period ** (5 - k))
    return worst
