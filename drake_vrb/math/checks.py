"""Argument checks shared by the systems and loaders; every message names what it checks."""

import math

import numpy as np

# Relative slack of "at least d apart" comparisons (round-off only).
RTOL = 1e-9


def check_num_quads(value, owner):
    """``int(value)`` if it is an integer >= 1, else ValueError naming ``owner``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer, float)) \
            or not float(value).is_integer() or value < 1:
        raise ValueError(f"{owner} num_quads: expected an integer >= 1, got {value!r}")
    return int(value)


def check_positive(value, name):
    """``float(value)`` if it is a positive finite number, else ValueError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name}: expected a positive finite number, got {value!r}")
    return float(value)


def check_non_negative(value, name):
    """``float(value)`` if it is a non-negative finite number, else ValueError."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not (math.isfinite(value) and value >= 0):
        raise ValueError(f"{name}: expected a non-negative finite number, got {value!r}")
    return float(value)


def finite_array(value, name, shape=None):
    """``value`` as a float array of ``shape`` (any shape if None) with finite entries."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as error:
        expected = "a numeric array" if shape is None else f"a numeric array of shape {tuple(shape)}"
        raise ValueError(f"{name}: expected {expected}, got {value!r}") from error
    if shape is not None and array.shape != tuple(shape):
        raise ValueError(f"{name}: expected shape {tuple(shape)}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name}: expected finite values, got NaN or inf")
    return array


def as_obstacles(obstacles, name="obstacles"):
    """Obstacles as ``(K, 3)`` finite rows ``[x, y, radius > 0]`` (world, m; vertical infinite
    cylinders); None or empty gives ``(0, 3)``."""
    if obstacles is None or np.size(obstacles) == 0:
        return np.zeros((0, 3))
    arr = np.asarray(obstacles, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name}: expected shape (K, 3) rows [x, y, radius], got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected finite numbers, got NaN or inf")
    if np.any(arr[:, 2] <= 0):
        raise ValueError(f"{name}: expected positive radii (column 2), got {arr[:, 2].tolist()}")
    return arr


# Sanity bounds of input numbers (docs/scenarios.md): beyond them a value is a mistake, and
# numbers such as 1e300 overflow squared distances (KD-trees, assignment costs).
COORDINATE_LIMIT = 1.0e4  # m, any position or length
ANGLE_LIMIT = 1.0e3  # rad, any angle (keyframed yaw may wind up over many turns)
TIME_LIMIT = 1.0e6  # s, any duration or time (11.6 days)
MAX_QUADS = 100_000  # a swarm: beyond, generating its formations alone takes minutes and gigabytes


def check_coordinates(values, name, limit=COORDINATE_LIMIT):
    """ValueError naming ``name`` if an entry of ``values`` is beyond +-``limit`` (m), infinite
    ones included; NaN is left to the caller's own finiteness check."""
    array = np.abs(np.asarray(values, dtype=float))
    beyond = array > limit
    if np.any(beyond):
        raise ValueError(f"{name}: coordinates within +-{limit:g} m expected, got {np.max(array[beyond]):g}")
    return values
