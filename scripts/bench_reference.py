"""Plain NumPy/SciPy references for scripts/bench.py: what a careful user writes without jaxgrasp.

One restart at a time, no JAX, and nothing here imports jaxgrasp (the library never imports this
file either). The benchmark hands in the object's arrays (points, inward normals, centre, torque
scale) and the cone edges from `jg.cone_edges`, so that both sides use the same cone basis.

- `wrench_table`: the primitive wrenches w = (s, (p - c) x s / rho) of every point, (N, m, 6).
- `simplex_alg2`: Algorithm 2 for seven frictionless fingers. Each iteration inverts the 7x7
  matrix M = [[v_1 .. v_7], [1 .. 1]] (rows (a_k, b_k) of M^-1 are barycentric functions), takes
  the facet F_Q opposite q = argmin b_k / |a_k|, the candidates Omega_C = {w : beta_q(w) < 0} not in
  the grasp, and scores every (candidate, j != q) swap by inverting its own 7x7 matrix, in
  batches (np.linalg.inv on (C*6, 7, 7)).
- `hull_alg2`: Algorithm 2 for frictional contacts with the paper's candidate set and no pruning:
  the ConvexHull of the grasp's n*m wrenches, F_Q = the facet with the largest offset (all
  coplanar pieces of it), the contacts with a vertex on F_Q, Omega_C = points with any primitive
  wrench strictly beyond F_Q's hyperplane, and one ConvexHull per candidate. "first" takes the
  first improving swap in (point index, contact) order, "best" the best of all.
- `hull_quality`, `quality_loop`: the largest-ball radius from one ConvexHull per grasp,
  -max(equations[:, -1]) when the origin is inside, else 0.

Both Algorithm 2 references take `follow=`, the library's path, only to break exact ties the
same way (see simplex_alg2); timings are of these functions alone.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.spatial import ConvexHull, QhullError

# The same thresholds as the library's, so that both sides agree on borderline points:
BEYOND_TOL = 1e-10  # a wrench is beyond a hyperplane when beta < -BEYOND_TOL (or offset > it)
COPLANAR_TOL = 1e-10  # Qhull facets whose equations differ by less than this are one facet
IMPROVE_RTOL = 1e-12  # a swap must improve the quality by more than this, relatively
FC_TOL = 1e-12  # a radius at or below this is not force closure
TIE_RTOL = 1e-9  # swaps whose qualities differ by less than this, relatively, tie
BATCH = 8192  # candidates per batched inverse (bounds memory on big objects)


def wrench_table(points, edges, center, rho):
    """Primitive wrenches of every point.

    Args:
      points: (N, 3) positions; edges: (N, m, 3) unit force directions (m = 1: the normal).
      center: (3,) torque centre; rho: torque scale.
    Returns:
      (N, m, 6) wrenches (s, (p - c) x s / rho).
    """
    arm = np.broadcast_to((np.asarray(points) - np.asarray(center))[:, None, :], edges.shape)
    return np.concatenate([edges, np.cross(arm, edges) / float(rho)], axis=-1)


class Run(NamedTuple):
    """One reference restart: the final grasp (n,), its quality, the quality at each iteration
    (initial first, final last), and the first iteration whose best swap tied with another
    (within TIE_RTOL; None if none: only then must the path match the library's exactly)."""

    grasp: np.ndarray
    quality: float
    history: list
    first_tie: int | None


# ------------------------------------------------------------------ seven frictionless fingers
def _simplex_rows(vertices):
    """(..., 7, 6) simplices -> a (..., 7, 6), b (..., 7) barycentric rows of M^-1."""
    shape = vertices.shape[:-2]
    m = np.ones(shape + (7, 7))
    m[..., :6, :] = np.swapaxes(vertices, -1, -2)
    try:
        inv = np.linalg.inv(m)
    except np.linalg.LinAlgError:  # an exactly singular matrix somewhere in the batch
        inv = np.full(m.shape, np.nan)
        flat, out = m.reshape(-1, 7, 7), inv.reshape(-1, 7, 7)
        for i in range(len(flat)):
            try:
                out[i] = np.linalg.inv(flat[i])
            except np.linalg.LinAlgError:
                pass
    return inv[..., :6], inv[..., 6]


def _simplex_scores(a, b):
    """Quality of simplices from their rows: min b_k / |a_k| when every b_k > 0, else 0."""
    with np.errstate(invalid="ignore", divide="ignore"):
        q = np.min(b / np.linalg.norm(a, axis=-1), axis=-1)
    ok = np.all(b > 0, axis=-1) & np.isfinite(q) & (q > FC_TOL)
    return np.where(ok, q, 0.0)


def simplex_quality(vertices):
    """Largest-ball radius of one (7, 6) simplex about the origin; 0 when not force closure."""
    a, b = _simplex_rows(np.asarray(vertices, dtype=np.float64))
    return float(_simplex_scores(a, b))


def _swap(before, after):
    """(point, position) of the one swap from grasp `before` to `after`, or None."""
    diff = np.flatnonzero(np.asarray(before) != np.asarray(after))
    return (int(after[diff[0]]), int(diff[0])) if len(diff) == 1 else None


def _follow(follow, g, step):
    """The library's next swap when the reference is still on the library's path, else None."""
    if follow is None or step + 1 >= len(follow) or not np.array_equal(follow[step], g):
        return None
    return _swap(follow[step], follow[step + 1])


def simplex_alg2(wrenches, grasp, strategy="best", max_iter=200, follow=None):
    """Algorithm 2, seven frictionless fingers, one restart.

    Args:
      wrenches: (N, 6) the primitive wrench of every point.
      grasp: (7,) initial contacts; strategy: "best" or "first" (first improving swap in
        (point index, replaced vertex) order).
      follow: None, or the library's grasps after each swap (its path, initial first). Exact
        ties are common (every swap whose new nearest facet is the one opposite the new point
        scores the same), and the library breaks them by rounding; with `follow`, a tie among
        the reference's best swaps (within TIE_RTOL) goes to the library's swap when that swap is
        one of them. Nothing else changes: a library swap that is not a best one is not taken.
    Returns:
      Run(grasp (7,), quality, history (qualities, initial first), first_tie).
    """
    g = np.array(grasp, dtype=np.int64)
    history, first_tie = [], None
    while True:
        a, b = _simplex_rows(wrenches[g])
        quality = float(_simplex_scores(a, b))
        history.append(quality)
        if quality <= 0 or len(history) > max_iter:
            return Run(g, quality, history, first_tie)
        q = int(np.argmin(b / np.linalg.norm(a, axis=1)))
        beta_q = wrenches @ a[q] + b[q]
        beyond = beta_q < -BEYOND_TOL
        beyond[g] = False
        candidates = np.flatnonzero(beyond)
        columns = np.array([j for j in range(7) if j != q])
        threshold = quality * (1 + IMPROVE_RTOL)
        chosen, all_scores = None, []
        for start in range(0, len(candidates), BATCH):
            cand = candidates[start : start + BATCH]
            trial = np.broadcast_to(wrenches[g], (len(cand), 6, 7, 6)).copy()  # (C, j, vertex, 6)
            trial[:, np.arange(6), columns, :] = wrenches[cand][:, None, :]
            scores = _simplex_scores(*_simplex_rows(trial))  # (C, 6)
            if strategy == "first":
                hits = np.flatnonzero(scores.ravel() > threshold)
                if len(hits):
                    c, col = divmod(int(hits[0]), 6)
                    chosen = (cand[c], columns[col])
                    break
            else:
                all_scores.append(scores)
        if all_scores:
            scores = np.concatenate(all_scores)
            c, col = divmod(int(np.argmax(scores)), 6)  # lowest (point, vertex) of the max
            if scores[c, col] > threshold:
                chosen = (candidates[c], columns[col])
                tied = scores >= scores[c, col] * (1 - TIE_RTOL)
                if np.sum(tied) > 1:
                    first_tie = len(history) - 1 if first_tie is None else first_tie
                    theirs = _follow(follow, g, len(history) - 1)
                    if theirs is not None and theirs[1] in columns:
                        i = np.searchsorted(candidates, theirs[0])
                        col = int(np.flatnonzero(columns == theirs[1])[0])
                        if i < len(candidates) and candidates[i] == theirs[0] and tied[i, col]:
                            chosen = theirs
        if chosen is None:
            return Run(g, quality, history, first_tie)
        g[chosen[1]] = chosen[0]


# ----------------------------------------------------------------------- hulls (frictional)
def _hull(points):
    try:
        return ConvexHull(points)
    except (QhullError, ValueError):  # flat or degenerate wrench set: no hull
        return None


def hull_quality(wrenches):
    """Largest-ball radius of CH(wrenches (k, 6)): -max(equations[:, -1]) if the origin is
    strictly inside, else 0."""
    h = _hull(np.asarray(wrenches, dtype=np.float64))
    if h is None:
        return 0.0
    q = -float(np.max(h.equations[:, -1]))
    return q if q > FC_TOL else 0.0


def quality_loop(table, grasps):
    """(B,) largest-ball radius of each (B, n) grasp of a (N, m, 6) table, one hull per grasp."""
    return np.array([hull_quality(table[g].reshape(-1, 6)) for g in np.asarray(grasps)])


def hull_alg2(table, grasp, strategy="best", max_iter=200, follow=None):
    """Algorithm 2 with one ConvexHull per candidate (the paper's candidate set, no pruning).

    Args:
      table: (N, m, 6) primitive wrenches; grasp: (n,) initial contacts.
      strategy: "best" (the best swap of each iteration) or "first" (the first improving swap in
        (point index, contact position) order).
      follow: as simplex_alg2 (strategy "best" only).
    Returns:
      Run (as simplex_alg2).
    """
    m = table.shape[1]
    g = np.array(grasp, dtype=np.int64)
    quality = hull_quality(table[g].reshape(-1, 6))
    history, first_tie = [quality], None
    while quality > 0 and len(history) <= max_iter:
        h = _hull(table[g].reshape(-1, 6))
        eq = h.equations
        f = int(np.argmax(eq[:, -1]))
        same = np.all(np.abs(eq - eq[f]) < COPLANAR_TOL, axis=1)
        contacts = np.unique(np.unique(h.simplices[same]) // m)
        beyond = np.max(table @ eq[f, :6] + eq[f, 6], axis=1) > BEYOND_TOL
        beyond[g] = False
        threshold = quality * (1 + IMPROVE_RTOL)
        best, best_q, scores = None, threshold, {}
        for c in np.flatnonzero(beyond):
            for j in contacts:
                trial = g.copy()
                trial[j] = c
                q = hull_quality(table[trial].reshape(-1, 6))
                scores[int(c), int(j)] = q
                if q > best_q:
                    best, best_q = trial, q
                    if strategy == "first":
                        break
            if best is not None and strategy == "first":
                break
        if best is None:
            break
        if strategy == "best" and sum(q >= best_q * (1 - TIE_RTOL) for q in scores.values()) > 1:
            first_tie = len(history) - 1 if first_tie is None else first_tie
            theirs = _follow(follow, g, len(history) - 1)
            if theirs is not None and scores.get(theirs, 0.0) >= best_q * (1 - TIE_RTOL):
                best, best_q = g.copy(), scores[theirs]
                best[theirs[1]] = theirs[0]
        g, quality = best, best_q
        history.append(quality)
    return Run(g, quality, history, first_tie)
