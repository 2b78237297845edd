"""A cheap proof that a wrench set's largest ball is small: a local ascent in its polar.

Any unit u bounds the largest-ball quality of CH(W) from above, Q(W) <= h_W(u) = max_i u·w_i.
Frictional Algorithm 2 tries candidates in order of such a bound, and most of those it tries
lose: their quality is at most the best one found. A direction with h_W(u) <= that quality
proves it without a hull (a Qhull run costs 1.3–1.6 ms in 6-D; a proof here 0.3–0.4 ms).

The direction is searched for in the polar P = {x : W x <= 1}: the facet {u·w = d} of CH(W)
is the vertex u/d of P, so the facets nearest the origin are the vertices of P farthest from
it. |x| is convex, so from any point of P it grows along some edge unless the point is a local
maximum; the ascent walks from x = u0/h_W(u0), along the face it lies on while that face is not
a vertex, then from vertex to vertex along the edge that ends farthest, until 1/|x| (which is
h_W(x/|x|)) reaches the target or no edge leads farther. A local maximum need not be the global
one, and degenerate vertices (one contact's m coplanar wrenches) hide edges, so the search can
fail: the caller then builds the hull. It never errs: whatever the walk, the direction it
returns has its support computed from W, and the caller compares that with the target.

An edge no row of W blocks means P is unbounded: the origin is not inside CH(W), and the edge
direction d has W d <= 0, a quality of 0.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from jaxgrasp._src.tolerances import ASCENT_ACTIVE_TOL, ASCENT_BLOCK_TOL, ASCENT_FACE_RTOL

# Bases tried at a degenerate vertex before it counts as a local maximum.
VERTEX_BASES = 4

# Steps per walk at most (the walks that succeed take 1–4).
ASCENT_STEPS = 12


def short_direction(wrenches, directions, target):
    """A unit direction u with h_W(u) <= target, or None when the ascent finds none.

    Args:
      wrenches: (k, 6) W; directions: (U, 6) unit directions, the walk starts at the one of
        least support; target: the support to reach (positive).

    One start: in frictional Algorithm 2 (the knight with 3 and 4 fingers, the YCB drill with 4)
    it proved 82–94 % of the losing candidates that reach it, in 0.3–0.4 ms; two or three starts
    proved 88–97 %, but a winning candidate, which must fail every start before its hull is
    built, then cost 1.5–2 ms instead of 0.7–0.8, and the whole came out slower.
    """
    start = directions[np.argmin(np.max(wrenches @ directions.T, axis=0))]
    return _ascend(wrenches, start, target)


def _support(wrenches, u):
    return float(np.max(wrenches @ u))


def _ascend(wrenches, start, target):
    """The walk from one start: a unit u with h_W(u) <= target, or None."""
    h = _support(wrenches, start)
    if h <= target:
        return start
    x = start / h
    face, seen = np.zeros((0, 6)), np.zeros(len(wrenches), bool)  # face: orthonormal rows
    for _ in range(ASCENT_STEPS):
        slack = 1.0 - wrenches @ x
        active = slack <= ASCENT_ACTIVE_TOL
        if len(face) < 6:  # the active rows' span, grown by the rows that became active
            face = _grow(face, wrenches[active & ~seen])
            seen |= active
        if len(face) < 6:
            edges = (x - face.T @ (face @ x))[:, None]  # x's projection onto the face
            if edges[:, 0] @ edges[:, 0] <= 1e-24 * (x @ x):  # x is normal to the face
                inside = np.linalg.svd(face)[2][len(face)]  # a direction in it, both ways
                edges = np.stack([inside, -inside], axis=1)
            x, free = _step(wrenches, slack, x, edges)
        else:
            x, free = _vertex_step(wrenches, slack, np.flatnonzero(active), x)
        if x is None:
            return None  # no edge leads farther: a local maximum (or hidden edges)
        u = x / np.linalg.norm(x)  # (an unbounded edge: its direction)
        if free or _support(wrenches, u) <= target:
            return u if _support(wrenches, u) <= target else None
    return None


def _grow(face, rows):
    """The orthonormal (r, 6) face extended by the (a, 6) rows that leave its span."""
    for row in rows:
        rest = row - face.T @ (face @ row)
        norm = np.linalg.norm(rest)
        if norm > ASCENT_FACE_RTOL * np.linalg.norm(row):
            face = np.vstack([face, rest / norm])
    return face


def _vertex_step(wrenches, slack, active, x):
    """From a vertex x, the farthest end of the edges that leave a basis of the active rows.

    The edges of a degenerate vertex (more than six active rows, such as one contact's m
    coplanar wrenches) can be blocked at once by another active row: the bases that swap the
    blocking row in are tried then, up to VERTEX_BASES. Returns _step's pair."""
    rows = wrenches[active]
    basis = active if len(active) == 6 else active[_independent(rows)]
    tried = {tuple(sorted(basis))}
    queue = [basis]
    while queue and len(tried) <= VERTEX_BASES:
        basis = queue.pop(0)
        edges = -np.linalg.inv(wrenches[basis])  # column k keeps every basis row tight but row k
        end, free = _step(wrenches, slack, x, edges)
        if end is not None:
            return end, free
        along = rows @ edges  # (A, 6): every edge of this basis is blocked at once
        for k in range(6):
            for r in active[along[:, k] > ASCENT_BLOCK_TOL * np.linalg.norm(edges[:, k])]:
                swapped = basis.copy()
                swapped[k] = r
                key = tuple(sorted(swapped))
                if key not in tried and abs(np.linalg.det(wrenches[swapped])) > 1e-12:
                    tried.add(key)
                    queue.append(swapped)
    return None, False


def _independent(rows):
    """Six linearly independent rows of (A, 6) rows of rank 6, the best conditioned first."""
    return scipy.linalg.qr(rows.T, pivoting=True, mode="r")[1][:6]


def _step(wrenches, slack, x, edges):
    """(the end farthest from the origin of the (6, E) edges from x, as far as no row of W
    blocks them, whether it is unbounded), or (None, False) when none ends farther than x."""
    along = wrenches @ edges  # (k, E)
    # The face's own rows have w·d = 0 up to rounding, which must not block a step
    blocked = along > ASCENT_BLOCK_TOL * np.sqrt(np.sum(edges * edges, axis=0))
    steps = np.full(along.shape, np.inf)
    np.divide(np.maximum(slack, 0.0)[:, None], along, out=steps, where=blocked)
    step = np.min(steps, axis=0)  # (E,)
    if step.max() == np.inf:  # P is unbounded along this edge: W d <= 0, the origin is not inside
        return edges[:, int(np.argmax(step))], True
    ends = x[:, None] + step * edges
    far = np.sum(ends * ends, axis=0)
    k = int(np.argmax(far))
    if far[k] <= (x @ x) * (1 + 1e-12):
        return None, False
    return ends[:, k], False
