"""One tick of the safety layer, as a pure vectorized function (:func:`filter_step`).

Per quad the state is the previous OUTPUT jet x(t-h) (world, ``(5, 3)``: derivative order
0..4, xyz) and a small memory. Every tick gives each quad two continuations of x(t-h) as C4
trajectories (their jets agree up to order 4; only the crackle differs):

* **free**: the deviation d = x - x_nom follows ``d^(5) = -K (d - c)`` (five poles), chasing the
  target c = (q, q', 0, 0, 0) where q is a virtual offset whose error is capped at
  ``rejoin_error`` and which shrinks at most at ``rejoin_speed``. With d = q = 0 the output is
  the nominal bit for bit. After contact the pull and the target velocity are turned
  tangential where they point into the constraint (the detour; ties: counter-clockwise round a
  cylinder, keep right for a pair), so a quad flows round instead of stalling;
* **brake**: x_brake = Phi_b x(t-h), the brake of :mod:`drake_vrb.safety.braking`.

The output is the DIRECTIONAL brake ``x = x_free + Pi (x_brake - x_free)``, Pi the orthogonal
projector onto the constraint normals the quad must brake along (Pi = 0 free, Pi = I full
brake): braking the certifying normal restores that certificate exactly
(:mod:`drake_vrb.safety.certificates`), so the quad slides along the constraint. A resolution
loop adds failing directions (for a failing pair, first only to the member approaching faster)
until every certificate holds; braking everything is always valid, so the loop ends with a
certified state. Each (quad, cylinder) entry and each close pair not certified along its
radial direction keeps the direction that certified it (the memory), which is what keeps the
induction sound while directions rotate. Entries outside the near lists are certified by the
rotation-invariant path bound for every state the loop can choose (the search radii are sized
for that). The loop starts from the certificates the free candidate fails and looks at a quad's
other pairs only once it moves that quad, so its cost follows the quads it brakes.
"""

import dataclasses

import numpy as np

from drake_vrb.geometry.shapes import HORIZON
from drake_vrb.safety.braking import BrakeDesign
from drake_vrb.safety.certificates import (
    accel_certificate,
    as_shape_table,
    candidate_pairs,
    candidate_pairs_of,
    free_certificates,
    jet_path_bounds,
    near_obstacle_entries,
    obstacle_certificate,
    pair_certificate,
)
from drake_vrb.safety.rejoin import free_candidate

MODE_FREE, MODE_SLIDE, MODE_BRAKE = 0, 1, 2  # Pi = 0, 0 < rank Pi < 3, Pi = I


@dataclasses.dataclass(frozen=True)
class SafetyConstants:
    """Everything one tick needs (SI units).

    Attributes:
        brake: the BrakeDesign for this tick.
        period: s, the tick.
        separation: D, m, the smallest distance between references, measured in the metric
            ``metric`` = diag(1, 1, 1/gamma) (an ellipsoid gamma times taller than wide).
        metric: ``(3,)`` the diagonal of that metric.
        margin: m, the smallest distance from a reference to a cylinder surface.
        accel_horizontal, accel_up, accel_down: m/s^2, the acceleration box the references
            keep (|a_xy|, a_z up, a_z down) -- within the quads' thrust and tilt limits.
        rejoin_error: m, the largest position error the re-joining chain is shown.
        rejoin_speed: m/s, the fastest the virtual offset q shrinks; q_rate: 1/s, its rate.
        slow_onset, slow_distance: m; the VRB speed scale is 1 while the largest deviation is
            below slow_onset and falls linearly to 0 over the next slow_distance.
        tolerance: m, round-off allowance in the accounting of violations.
        max_rounds: resolution rounds before braking everything (never reached in practice).
        mover_horizon: s over which a moving shape's reach is certified against (the time a
            braked reference takes to come to rest, near enough).
    """

    brake: BrakeDesign
    period: float
    separation: float
    metric: np.ndarray
    margin: float
    accel_horizontal: float
    accel_up: float
    accel_down: float
    rejoin_error: float = 0.5
    rejoin_speed: float = 1.0
    q_rate: float = 1.0
    slow_onset: float = 1.0
    slow_distance: float = 2.0
    tolerance: float = 1e-9
    max_rounds: int = 64
    mover_horizon: float = 1.25


def initial_memory(num_quads):
    """The memory of a swarm at its first tick (nothing remembered yet)."""
    empty = np.zeros(0, np.int64)
    return {"q": np.zeros((num_quads, 3)), "obs_codes": empty, "obs_n": np.zeros((0, 3)),
            "pair_codes": empty, "pair_n": np.zeros((0, 3)),
            "contact_owner": np.zeros(0, np.intp), "contact_normal": np.zeros((0, 3))}


def _apply(Phi, x):
    """Phi (5, 5) along axis 1 of x (N, 5, 3)."""
    return np.matmul(Phi, x)


def _project(Pi, x):
    """Pi (N, 3, 3) on each derivative order of x (N, 5, 3)."""
    return x @ np.swapaxes(Pi, 1, 2)


def _projector(G):
    """Orthogonal projectors (n,3,3) onto range(G) for PSD Gram sums G (n,3,3)."""
    w, V = np.linalg.eigh(G)
    keep = w > 1e-9 * np.maximum(w[:, -1:], 1e-300)
    keep &= w[:, -1:] > 0
    return np.einsum("nai,ni,nbi->nab", V, keep.astype(float), V), keep.sum(1)


# ---------------------------------------------------------------- the step -------------------


def _recall(codes, store_codes, store_n):
    """The directions stored for `codes` (store sorted by code): ``(found (M,), n (M, d))``,
    rows of n zero where nothing is stored."""
    n = np.zeros((codes.size, store_n.shape[1]))
    if store_codes.size == 0 or codes.size == 0:
        return np.zeros(codes.size, bool), n
    pos = np.minimum(np.searchsorted(store_codes, codes), store_codes.size - 1)
    found = store_codes[pos] == codes
    n[found] = store_n[pos[found]]
    return found, n


def _stats(x, nom, mode, c, on_nominal=False, **counts):
    largest = 0.0
    if not on_nominal and len(x):
        largest = float(np.sqrt(np.einsum("nd,nd->n", x[:, 0] - nom[:, 0], x[:, 0] - nom[:, 0]).max()))
    stats = {"entry_violations": 0, "unresolved": 0, "accel_unresolved": 0, "rounds": 0, "accel_brakes": 0,
             "mover_lost": 0,
             "num_pairs": 0, "num_obstacle_entries": 0,
             "min_obstacle_certificate": np.inf, "min_pair_certificate": np.inf}
    stats.update(counts)
    stats.update(free=int((mode == MODE_FREE).sum()), slide=int((mode == MODE_SLIDE).sum()),
                 brake=int((mode == MODE_BRAKE).sum()), max_deviation=largest,
                 intervening_share=float((mode != MODE_FREE).mean()) if len(mode) else 0.0,
                 speed_scale=float(np.clip(1.0 - (largest - c.slow_onset) / c.slow_distance, 0.0, 1.0)))
    return stats


def _free_step(x_free, q, nom, certificates, c, on_nominal=False):
    """The step when the free candidate itself is certified: every (quad, cylinder) entry and
    every pair either passes the ball bound at x_free (its braking path cannot reach the
    constraint) or its radial certificate at x_free (``certificates``, what
    :func:`free_certificates` found), and the acceleration certificate holds. Then nothing is
    braked and the output is x_free (the nominal itself when ``on_nominal``). Returns the step's
    result, or None when something must be braked."""
    certified, entries, num_pairs, min_obstacle, min_pair, _ = certificates
    if not certified or (accel_certificate(x_free, c) < 0).any():
        return None
    N = x_free.shape[0]
    memory = initial_memory(N)
    memory["q"] = q
    memory["on_nominal"] = on_nominal     # the next tick's free candidate is its nominal
    mode = np.full(N, MODE_FREE)
    stats = _stats(x_free, nom, mode, c, on_nominal, num_pairs=num_pairs, num_obstacle_entries=entries,
                   min_obstacle_certificate=min_obstacle, min_pair_certificate=min_pair)
    return x_free, mode, stats, memory


def filter_step(x_prev, nom_prev, nom, obstacles, c, memory=None):
    """One tick of the safety layer.

    Args:
        x_prev: ``(N, 5, 3)`` the previous OUTPUT jets (world; derivative order 0..4, xyz).
        nom_prev, nom: ``(N, 5, 3)`` the previous and the current nominal jets.
        obstacles: a ShapeTable (:mod:`drake_vrb.geometry.shapes`), or ``(K, 3)`` rows
            ``[x, y, radius]`` (world, m) of vertical cylinders.
        c: SafetyConstants.
        memory: what the previous tick returned (None at the first tick: x_prev is then
            checked with radial directions and any failure counted in
            ``stats["entry_violations"]`` -- the guarantee holds from a certified state on).
    Returns:
        ``(x (N, 5, 3), mode (N,) MODE_*, stats dict, memory)``.
    """
    brake = c.brake
    x_prev = np.asarray(x_prev, float)
    nom_prev = np.asarray(nom_prev, float)
    nom = np.asarray(nom, float)
    shapes = as_shape_table(obstacles)
    N, K = x_prev.shape[0], len(shapes)
    s = c.metric
    empty_codes = np.zeros(0, np.int64)
    entry = memory is None
    if entry:
        memory = initial_memory(N)

    # ---- free candidate: the re-joining chain toward the (saturated, detoured) target; a
    # reference that was its nominal with nothing held back continues as the nominal
    if memory.get("on_nominal"):
        x_free, q = nom, memory["q"]
    else:
        x_free, q = free_candidate(x_prev, nom_prev, nom, memory, c)
    if not entry:    # (the entry tick also checks x_prev, below)
        certificates = free_certificates(x_free, shapes, c)
        free = _free_step(x_free, q, nom, certificates, c, on_nominal=x_free is nom or not (
            q.any() or np.any(x_free != nom)))
        if free is not None:
            return free
    stats = {"entry_violations": 0, "rounds": 0, "unresolved": 0, "accel_brakes": 0}
    # ---- brake candidate and the family x_free + Pi delta
    x_brake = _apply(brake.phi_brake, x_prev)
    delta = x_brake - x_free
    delta_p = np.sqrt(np.einsum("nd,nd->n", delta[:, 0], delta[:, 0]))
    B_delta = jet_path_bounds(delta, brake)     # B(Pi y) <= B(y) for any orthogonal projector Pi

    # ---- near (quad, shape) entries: every entry left out is certified by the ball bound at
    # x_prev and at every member of the family (so also by its radial direction); the reach is
    # horizontal for vertically infinite shapes, 3-D for the others
    if K:
        reach_prev = c.margin + np.stack([jet_path_bounds(x_prev, brake, 2), jet_path_bounds(x_prev, brake)])
        reach_next = c.margin + np.stack([jet_path_bounds(x_free, brake, 2), jet_path_bounds(x_free, brake)])
        reach_next += B_delta + delta_p
        o_row, o_col = near_obstacle_entries(x_prev[:, 0], reach_prev, x_free[:, 0], reach_next, shapes)
    else:
        o_row = o_col = np.zeros(0, np.intp)
    o_codes = o_row.astype(np.int64) * max(K, 1) + o_col
    # the certifying direction of each entry at x_prev: the better of the stored and the radial
    obs_n = np.zeros((0, 3))
    stats["mover_lost"] = 0
    if o_row.size:
        found, stored = _recall(o_codes, memory["obs_codes"], memory["obs_n"])
        g0, obs_n = obstacle_certificate(x_prev[o_row], shapes, o_col, c, stored, found)
        # a moving shape that came too close to certify (it moved beyond its bound, or a quad
        # could not brake away in time): braking cannot restore it and would pin the quad in
        # its way, so the quad keeps its free flow (the fields push it off) and it is counted
        lost = (g0 < -c.tolerance) & (shapes.rows[o_col, HORIZON] > 0)
        stats["entry_violations"] += int(np.count_nonzero((g0 < -c.tolerance) & ~lost))
        if lost.any():
            stats["mover_lost"] = int(np.count_nonzero(lost))
            keep = ~lost
            o_row, o_col, o_codes, obs_n = o_row[keep], o_col[keep], o_codes[keep], obs_n[keep]

    # ---- pairs (in S-space): a pair farther apart than D + r_i + r_j at x_free (r the family
    # radii) has g_ball >= 0 for every choice in the family (position moves <= |delta_p|,
    # B(S(y - ybar)) <= B(S(y_free - ybar)) + B(delta_y)). Listed: at the entry tick every
    # such pair and every pair the ball bound does not certify at x_prev; later ticks the pairs
    # failing radially at x_free (every other pair holds there), and all pairs of a quad once
    # the rounds move it off x_free.
    points = x_free[:, 0] * s
    rad = np.zeros(N)
    pairs = np.zeros((0, 2), np.intp)
    if N > 1:
        ybar = np.median(x_free[:, 1:], axis=0)
        rad = jet_path_bounds(x_free, brake, 3, ybar, s) + B_delta + delta_p
        if entry:
            ybp = np.median(x_prev[:, 1:], axis=0)
            pairs = np.concatenate([candidate_pairs(points, rad, c.separation), candidate_pairs(
                x_prev[:, 0] * s, jet_path_bounds(x_prev, brake, 3, ybp, s), c.separation)])
        else:
            pairs = certificates[5]
    listed = np.full(N, entry)      # quads all of whose pairs are listed
    # per listed pair: its code, its running certificate at x with the direction achieving it,
    # and its certifying direction at x_prev (the better of the stored and the radial), found
    # only where the radial direction fails at some member of the family
    pl = {"pairs": np.zeros((0, 2), np.intp), "codes": empty_codes, "g": np.zeros(0), "best": np.zeros((0, 3)),
          "n": np.zeros((0, 3)), "has_n": np.zeros(0, bool)}

    def add_pairs(new):
        codes = new[:, 0].astype(np.int64) * N + new[:, 1]
        codes, first = np.unique(codes, return_index=True)
        fresh = ~np.isin(codes, pl["codes"], assume_unique=True)
        if fresh.any():
            M = int(fresh.sum())
            for key, value in (("pairs", new[first[fresh]]), ("codes", codes[fresh]), ("g", np.full(M, np.inf)),
                               ("best", np.zeros((M, 3))), ("n", np.zeros((M, 3))), ("has_n", np.zeros(M, bool))):
                pl[key] = np.concatenate([pl[key], value])

    def fallback_directions(sel):
        sel = sel[~pl["has_n"][sel]]
        if sel.size:
            found, stored = _recall(pl["codes"][sel], memory["pair_codes"], memory["pair_n"])
            g0, pl["n"][sel] = pair_certificate(x_prev, pl["pairs"][sel], c, stored, found)
            pl["has_n"][sel] = True
            stats["entry_violations"] += int((g0 < -c.tolerance).sum())

    add_pairs(pairs)
    if entry:
        fallback_directions(np.arange(len(pl["pairs"])))

    stats["accel_entry_violations"] = int((accel_certificate(x_prev, c) < -c.tolerance).sum())

    # ---- resolution rounds: check the family member of every quad, brake the failing
    # certificates' fallback directions (guaranteed to restore them), re-project
    G = np.zeros((N, 3, 3))         # Gram sums of the directions each quad brakes along
    Pi = np.zeros((N, 3, 3))
    x = x_free.copy()
    c_owner, c_normal = [], []
    active = np.ones(N, bool)       # quads whose state changed since their last check

    def rank_of(Pi_):
        return np.rint(np.einsum("naa->n", Pi_)).astype(int)

    def add_dirs(owner, m):
        m = m / np.maximum(np.linalg.norm(m, axis=1, keepdims=True), 1e-300)
        np.add.at(G, owner, m[:, :, None] * m[:, None, :])

    # running certificates at x (the better of radial and fallback direction) and the direction
    # achieving each, updated for the entries of every quad whose x changed
    g_o, best_obs_n = np.full(o_row.size, np.inf), obs_n.copy()

    def certified(sel_o, sel_p):
        go = gp = None
        if sel_o.size:
            go, best_obs_n[sel_o] = obstacle_certificate(x[o_row[sel_o]], shapes, o_col[sel_o], c, obs_n[sel_o],
                                                         np.ones(sel_o.size, bool))
            g_o[sel_o] = go
        if sel_p.size:
            gp, pl["best"][sel_p] = pair_certificate(x, pl["pairs"][sel_p], c)
            fails = sel_p[gp < 0]
            if fails.size:          # where the radial direction fails, also try the fallback
                fallback_directions(fails)
                gp[gp < 0], pl["best"][fails] = pair_certificate(x, pl["pairs"][fails], c, pl["n"][fails],
                                                                 np.ones(fails.size, bool))
            pl["g"][sel_p] = gp
        return go, gp

    converged = False
    for rounds in range(max(c.max_rounds, 4 * N + 8)):
        sel_o = np.flatnonzero(active[o_row]) if o_row.size else np.zeros(0, np.intp)
        pairs = pl["pairs"]
        sel_p = np.flatnonzero(active[pairs[:, 0]] | active[pairs[:, 1]])
        go, gp = certified(sel_o, sel_p)
        changed = np.zeros(N, bool)
        sel_a = np.flatnonzero(active & (rank_of(Pi) < 3))
        if sel_a.size:
            bad = sel_a[accel_certificate(x[sel_a], c) < 0]
            if bad.size:
                G[bad] += np.eye(3)
                changed[bad] = True
                stats["accel_brakes"] += int(bad.size)
        if go is not None and (go < 0).any():
            bad = sel_o[go < 0]
            owner = o_row[bad]
            m = obs_n[bad]
            add_dirs(owner, m)
            c_owner.append(owner)
            c_normal.append(m)
            changed[owner] = True
        if gp is not None and (gp < 0).any():
            # Braking m = S n on BOTH members restores the pair for sure; first brake only the
            # member approaching faster along m (the "culprit"), the other one only if the
            # pair still fails with m already braked by the first (so a quad pushed from
            # behind keeps its sideways escape instead of being pinned).
            bad = sel_p[gp < 0]
            i, j = pairs[bad, 0], pairs[bad, 1]
            m = pl["n"][bad] * s
            m = m / np.linalg.norm(m, axis=1, keepdims=True)
            in_i = np.abs(m - (Pi[i] @ m[:, :, None])[..., 0]).max(1) < 1e-9
            in_j = np.abs(m - (Pi[j] @ m[:, :, None])[..., 0]).max(1) < 1e-9
            i_first = (-(m * x[i, 1]).sum(1)) >= (m * x[j, 1]).sum(1)
            to_i = ~in_i & (i_first | in_j)
            to_j = ~in_j & (~i_first | in_i)
            both_in = in_i & in_j       # only round-off can leave such a pair failing
            to_i |= both_in
            to_j |= both_in
            add_dirs(np.concatenate([i[to_i], j[to_j]]), np.concatenate([m[to_i], m[to_j]]))
            c_owner += [i[to_i], j[to_j]]
            c_normal += [m[to_i], -m[to_j]]
            changed[i[to_i]] = True
            changed[j[to_j]] = True
        stats["rounds"] = rounds
        if not changed.any():
            converged = True
            break
        idx = np.flatnonzero(changed)
        before = Pi[idx].copy()
        Pi[idx], _ = _projector(G[idx])
        still = np.abs(Pi[idx] - before).max(axis=(1, 2)) <= 1e-12
        if still.any():
            # a failing direction was already braked (round-off, or an uncertified entry
            # state): brake those quads along everything -- once; a quad already braking
            # fully cannot do more (its failures are counted as unresolved at the end)
            stuck = idx[still]
            full = np.abs(Pi[stuck] - np.eye(3)).max(axis=(1, 2)) <= 1e-12
            G[stuck[~full]] += np.eye(3)
            Pi[stuck[~full]] = np.eye(3)
            changed[stuck[full]] = False
            idx = np.flatnonzero(changed)
        x[idx] = x_free[idx] + _project(Pi[idx], delta[idx])
        fresh = idx[~listed[idx]]
        if fresh.size and N > 1:    # the moved quads' pairs, to be checked next round
            add_pairs(candidate_pairs_of(points, rad, c.separation, fresh))
            listed[fresh] = True
        active = changed
        if not active.any():
            converged = True
            break
    if not converged:       # (cannot happen: <= 4 changes per quad) -- all-brake is valid
        Pi[:] = np.eye(3)
        x = x_brake.copy()
        stats["all_brake_fallback"] = True
        if N > 1:
            add_pairs(candidate_pairs(points, rad, c.separation))
        certified(np.arange(o_row.size), np.arange(len(pl["pairs"])))

    # ---- outputs, memory
    rank = np.rint(np.einsum("naa->n", Pi)).astype(int)
    mode = np.where(rank == 0, MODE_FREE, np.where(rank >= 3, MODE_BRAKE, MODE_SLIDE))
    x[rank == 0] = x_free[rank == 0]          # bit for bit where nothing was braked
    new_mem = {"q": q,
               "contact_owner": np.concatenate(c_owner) if c_owner else np.zeros(0, np.intp),
               "contact_normal": np.concatenate(c_normal) if c_normal else np.zeros((0, 3)),
               "obs_codes": o_codes, "obs_n": best_obs_n}
    # only pairs certified along another than the radial direction need theirs remembered (the
    # radial direction at x is the next tick's radial direction at x_prev)
    keep = np.flatnonzero(pl["has_n"])
    order = np.argsort(pl["codes"][keep])
    new_mem["pair_codes"], new_mem["pair_n"] = pl["codes"][keep][order], pl["best"][keep][order]
    g_p = pl["g"]
    stats["unresolved"] += int((g_o < -c.tolerance).sum() + (g_p < -c.tolerance).sum())
    stats["min_obstacle_certificate"] = float(g_o.min()) if g_o.size else np.inf
    # (pairs left unlisted hold at x_free, where they stay: the free check's smallest of them
    # bounds theirs from below)
    stats["min_pair_certificate"] = min(float(g_p.min()) if g_p.size else np.inf,
                                        np.inf if entry else certificates[4])
    num_pairs = len(g_p) + (0 if entry else certificates[2] - len(certificates[5]))
    return x, mode, _stats(x, nom, mode, c, accel_unresolved=int((accel_certificate(x, c) < -c.tolerance).sum()),
                           num_pairs=int(num_pairs), num_obstacle_entries=int(o_row.size), **stats), new_mem
