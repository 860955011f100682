"""Compiled twin of the inter-quad field V3 (see drake_vrb.math.compiled).

:func:`drake_vrb.fields.fields.v3_pair_field` takes a dozen numpy passes over the candidate
pairs and two ``bincount`` scatters; at 5000 quads re-forming, with tens of thousands of
candidates, that is most of the fields' cost. :func:`pair_forces_kernel` does the same
arithmetic in one pass per pair, in the same order, and :func:`gather_kernel` sums each quad's
pair forces in pair order (as ``bincount`` adds them), so the result equals the numpy path's
(tests/fields/test_kernels.py). Both are parallel, over pairs and over quads: nothing is summed
across threads, so the result does not depend on their number.
"""

import math

import numpy as np
from numba import prange, types

from drake_vrb.math.compiled import (
    F8,
    IN1,
    IN2,
    INDEX1,
    INDEX2,
    OUT1,
    OUT2,
    OUT3,
    OUT_BOOL1,
    OUT_INDEX1,
    kernel,
    parallel_kernel,
)


@kernel()
def _profile(distance, clearance, exponent_scale, floor, scale):
    """``fields.ShiftedGaussian.__call__`` for one distance, step by step as numpy does it."""
    x = max(distance - clearance, 0.0)
    x = math.exp((x * x) * exponent_scale) - floor
    return max(x, 0.0) * scale


@parallel_kernel(types.int64(IN2, INDEX2, IN2, F8, F8, F8, F8, F8, F8, F8, OUT2, OUT1), items_arg=1, min_items=4096)
def pair_forces_kernel(r, pairs, smoothed, planar, zero_beyond, clearance, exponent_scale, floor, scale, has_smoothed,
                       force, active):
    """The force of each candidate pair (i, j) of ``pairs`` ``(M, 2)`` on i: positions ``r``
    ``(N, 3)`` and ``smoothed`` (used when ``has_smoothed``), the profile's constants; writes
    ``force`` ``(M, 3)`` and ``active`` ``(M,)`` (1 where the pair is inside the cut-off, else
    0 and no force), returns the number of active pairs."""
    for m in prange(pairs.shape[0]):
        i, j = pairs[m, 0], pairs[m, 1]
        ox, oy, oz = r[i, 0] - r[j, 0], r[i, 1] - r[j, 1], r[i, 2] - r[j, 2]
        if planar != 0.0:
            oz = 0.0
        gap = math.sqrt(ox * ox + oy * oy + oz * oz)
        reach = gap
        if has_smoothed != 0.0:
            lx, ly = smoothed[i, 0] - smoothed[j, 0], smoothed[i, 1] - smoothed[j, 1]
            lz = smoothed[i, 2] - smoothed[j, 2]
            if planar != 0.0:
                lz = 0.0
            reach = min(gap, math.sqrt(lx * lx + ly * ly + lz * lz))
        if not reach < zero_beyond:
            active[m] = 0.0
            force[m, 0] = force[m, 1] = force[m, 2] = 0.0
            continue
        active[m] = 1.0
        magnitude = _profile(reach, clearance, exponent_scale, floor, scale)
        if gap <= 1e-12:    # coincident: pushed apart along x
            force[m, 0], force[m, 1], force[m, 2] = magnitude, 0.0, 0.0
        else:
            ratio = magnitude / max(gap, 1e-12)
            force[m, 0], force[m, 1], force[m, 2] = ox * ratio, oy * ratio, oz * ratio
    count = 0
    for m in range(pairs.shape[0]):
        count += active[m] != 0.0
    return count


@parallel_kernel(types.void(IN2, IN1, INDEX1, INDEX1, INDEX1, INDEX1, OUT2), min_items=4096)
def gather_kernel(force, active, first_of_i, by_i, first_of_j, by_j, out):
    """``out`` ``(N, 3)``: for each quad q, the sum of the active forces of its pairs as i minus
    that of its pairs as j, each in pair order (``bincount``'s order). ``by_i`` lists the pairs
    by i (stably), ``first_of_i`` ``(N + 1,)`` where each quad's run starts; likewise for j."""
    for q in prange(out.shape[0]):
        for d in range(3):
            plus = 0.0
            for k in range(first_of_i[q], first_of_i[q + 1]):
                m = by_i[k]
                if active[m] != 0.0:
                    plus += force[m, d]
            minus = 0.0
            for k in range(first_of_j[q], first_of_j[q + 1]):
                m = by_j[k]
                if active[m] != 0.0:
                    minus += force[m, d]
            out[q, d] = plus - minus


def pair_index(pairs, num_quads):
    """``(first_of_i, by_i, first_of_j, by_j)`` of ``pairs`` ``(M, 2)`` for :func:`gather_kernel`."""
    out = []
    for end in (0, 1):
        by = np.argsort(pairs[:, end], kind="stable").astype(np.int64)
        first = np.zeros(num_quads + 1, np.int64)
        np.cumsum(np.bincount(pairs[:, end], minlength=num_quads), out=first[1:])
        out += [first, by]
    return tuple(out)


@parallel_kernel(types.int64(IN2, IN2, F8, IN2, IN1, OUT2, OUT2, OUT_INDEX1), min_items=4096)
def cylinders_near_kernel(p_flow, p_reference, has_reference, centres, reach_sq, distance_sq, nearest_sq, rows):
    """The quads within reach of some cylinder (``VectorFieldSystem._obstacle_field``): flow
    and reference positions ``(N, 3)`` (world), cylinder axes ``centres`` ``(K, 2)``, squared
    reaches ``(K,)``; writes the squared horizontal distances of the flow and the nearer of the
    two ``(N, K)``, and the near quads into ``rows`` (ascending); returns their count."""
    n, k_count = p_flow.shape[0], centres.shape[0]
    near = np.zeros(n, np.bool_)
    for i in prange(n):
        for k in range(k_count):
            ox, oy = p_flow[i, 0] - centres[k, 0], p_flow[i, 1] - centres[k, 1]
            distance_sq[i, k] = ox * ox + oy * oy
            nearest = distance_sq[i, k]
            if has_reference != 0.0:
                lx, ly = p_reference[i, 0] - centres[k, 0], p_reference[i, 1] - centres[k, 1]
                nearest = min(nearest, lx * lx + ly * ly)
            nearest_sq[i, k] = nearest
            if nearest < reach_sq[k]:
                near[i] = True
    count = 0
    for i in range(n):
        if near[i]:
            rows[count] = i
            count += 1
    return count


@kernel(types.void(IN2, INDEX1, IN2, IN2, OUT2, OUT_BOOL1))
def cylinders_lateral_kernel(p_flow, rows, velocity, centres, lateral, at_rest):
    """``fields.parting_direction`` up to its tanh, for the quads ``rows`` ``(M,)`` with world
    velocities ``(M, 3)``: the lateral offsets ``(M, K)`` (m) and the quads at rest ``(M,)``."""
    for m in range(rows.shape[0]):
        i = rows[m]
        vx, vy = velocity[m, 0], velocity[m, 1]
        speed = math.sqrt(vx * vx + vy * vy)
        hx, hy = vx / max(speed, 1e-12), vy / max(speed, 1e-12)
        at_rest[m] = speed <= 0.01
        for k in range(centres.shape[0]):
            lateral[m, k] = hx * (p_flow[i, 1] - centres[k, 1]) - hy * (p_flow[i, 0] - centres[k, 0])


@kernel(types.void(IN2, INDEX1, IN2, IN2, IN2, IN1, F8, F8, F8, F8, IN2, F8, OUT3, OUT3))
def cylinders_push_kernel(p_flow, rows, centres, distance_sq, nearest_sq, radii, clearance, exponent_scale, floor,
                          scale, turn, swirl, scaled, tangential):
    """``fields.v2_horizontal`` before its sums over the cylinders, for the quads ``rows``
    ``(M,)``: the radial pushes ``scaled`` ``(M, K, 2)`` and, from the parting senses ``turn``
    ``(M, K)``, the tangential ones ``swirl turn scaled`` ``(M, K, 2)`` (world, m/s)."""
    for m in range(rows.shape[0]):
        i = rows[m]
        for k in range(centres.shape[0]):
            surface = math.sqrt(nearest_sq[i, k]) - radii[k]
            magnitude = _profile(surface, clearance, exponent_scale, floor, scale)
            ratio = magnitude / max(math.sqrt(distance_sq[i, k]), 1e-12)
            sx, sy = ratio * (p_flow[i, 0] - centres[k, 0]), ratio * (p_flow[i, 1] - centres[k, 1])
            scaled[m, k, 0], scaled[m, k, 1] = sx, sy
            sense = swirl * turn[m, k]
            tangential[m, k, 0], tangential[m, k, 1] = sense * sx, sense * sy
