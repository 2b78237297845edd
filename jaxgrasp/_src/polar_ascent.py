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
h_W(x/|x|)) reaches the target or no edge leads farther. The face is kept as the projector onto
the span of the rows tight so far (Gram–Schmidt, largest remainder first); the six rows that
complete it are the first vertex's basis, and each vertex step swaps the blocking row in for the
one whose edge it took, as the simplex method pivots, so no vertex needs a factorisation of its
tight rows. A local maximum need not be the global one, and degenerate vertices (one contact's m
coplanar wrenches) hide edges, so the search can fail: the caller then builds the hull. It never
errs: whatever the walk, the direction it returns has its support computed from W, and the
caller compares that with the target.

An edge no row of W blocks means P is unbounded: the origin is not inside CH(W), and the edge
direction d has W d <= 0, a quality of 0.
"""

from __future__ import annotations

import math

import numpy as np

from jaxgrasp._src.tolerances import ASCENT_ACTIVE_TOL, ASCENT_BLOCK_TOL, ASCENT_FACE_RTOL

# Steps per walk at most (the walks that succeed take 1–4).
ASCENT_STEPS = 12


def short_direction(wrenches, directions, target, supports=None):
    """A unit direction u with h_W(u) <= target, or None when the ascent finds none.

    Args:
      wrenches: (k, 6) W; directions: (U, 6) unit directions, the walk starts at the one of
        least support; target: the support to reach (positive); supports: (U,) h_W on the
        directions, when the caller has them cheaper than W @ directions.T (they only choose
        the start: what is returned is checked against W itself).

    One start: in frictional Algorithm 2 (the knight with 3 and 4 fingers, the YCB drill with 4)
    it proved 82–94 % of the losing candidates that reach it, in 0.3–0.4 ms; two or three starts
    proved 88–97 %, but a winning candidate, which must fail every start before its hull is
    built, then cost 1.5–2 ms instead of 0.7–0.8, and the whole came out slower.
    """
    if supports is None:
        supports = np.max(wrenches @ directions.T, axis=0)
    start = directions[np.argmin(supports)]
    return _ascend(wrenches, start, target)


def _ascend(wrenches, start, target):
    """The walk from one start: a unit u with h_W(u) <= target, or None."""
    wx = wrenches @ start
    h = float(np.max(wx))
    if h <= target:
        return start
    x, wx = start / h, wx / h
    walk = _Face(wrenches)
    for _ in range(ASCENT_STEPS):
        slack = 1.0 - wx
        active = slack <= ASCENT_ACTIVE_TOL
        if len(walk.basis) < 6:
            walk.grow(active)
        if len(walk.basis) < 6:
            x, free = walk.face_step(slack, x)
        else:
            x, free = _vertex_step(wrenches, slack, x, walk.basis)
        if x is None:
            return None  # no edge leads farther: a local maximum (or hidden edges)
        norm = math.sqrt(float(x @ x))
        if not free:
            wx = wrenches @ x  # the next step's slack, and h_W(x / |x|) = max(W x) / |x|
            if float(np.max(wx)) > target * norm * (1 + 1e-12):
                continue
        u = x / norm  # (an unbounded edge: its direction)
        return u if float(np.max(wrenches @ u)) <= target else None  # u's own support decides
    return None


class _Face:
    """The face of the polar a walk is on: the span of the rows of W tight so far, as an
    orthonormal basis and its projector, and the rows that made it (the first vertex's basis)."""

    def __init__(self, wrenches):
        self.wrenches = wrenches
        self.norms2 = np.einsum("ij,ij->i", wrenches, wrenches)
        self.seen = np.zeros(len(wrenches), bool)
        self.projector = np.zeros((6, 6))
        self.rows, self.basis = [], []

    def grow(self, active):
        """Adds the newly tight rows that leave the span, the largest remainder first (one
        row, the usual case, without the pivoting)."""
        new = np.flatnonzero(active & ~self.seen)
        self.seen |= active
        if len(new) == 0:
            return
        rows = self.wrenches[new]
        rests = rows - rows @ self.projector
        n2 = np.einsum("ij,ij->i", rests, rests)
        floor = ASCENT_FACE_RTOL**2 * self.norms2[new]
        while len(self.basis) < 6:
            i = int(np.argmax(n2 - floor)) if len(new) > 1 else 0
            if n2[i] <= floor[i]:
                return
            e = rests[i] / math.sqrt(float(n2[i]))
            self.projector += np.multiply.outer(e, e)
            self.rows.append(e)
            self.basis.append(int(new[i]))
            if len(new) == 1:
                return
            floor[i] = np.inf
            rests -= np.multiply.outer(rests @ e, e)
            n2 = np.einsum("ij,ij->i", rests, rests)

    def face_step(self, slack, x):
        """_step along x's projection onto the face (which keeps its rows tight and takes x
        farther), or both ways along a direction in it when x is normal to it.

        The one edge is _step written out for a vector: most steps are face steps, and through
        _step the recorded walks took 0.32-0.35 ms instead of 0.27-0.29 (three fingers)."""
        d = x - self.projector @ x
        dd = float(d @ d)
        if dd <= 1e-24 * float(x @ x):
            inside = np.linalg.svd(np.array(self.rows))[2][len(self.rows)]
            return _step(self.wrenches, slack, x, np.stack([inside, -inside], axis=1))[:2]
        along = self.wrenches @ d
        blocked = along > ASCENT_BLOCK_TOL * math.sqrt(dd)
        if not blocked.any():  # P is unbounded along d: W d <= 0, the origin is not inside
            return d, True
        end = x + float(np.min(np.maximum(slack[blocked], 0.0) / along[blocked])) * d
        if float(end @ end) <= float(x @ x) * (1 + 1e-12):
            return None, False
        return end, False


def _vertex_step(wrenches, slack, x, basis):
    """From a vertex x, the farthest end of the edges that leave `basis` (six tight rows),
    whose list is then pivoted to the new vertex's: the blocking row replaces the one whose
    edge was taken. Returns _step's pair.

    At a degenerate vertex (more than six active rows, such as one contact's m coplanar
    wrenches) another active row can block every edge of the basis at once; the walk then
    stops there. (Trying the bases that swap a blocking row in, up to four, proved no loser
    more in 2,610 recorded walks of W2, W5 and W6, and took 2-5 % of an iteration.)"""
    edges = -np.linalg.inv(wrenches[basis])  # column k keeps every basis row tight but row k
    end, free, k, blocker = _step(wrenches, slack, x, edges)
    if end is not None:
        basis[k] = blocker
    return end, free


def _step(wrenches, slack, x, edges):
    """(the end farthest from the origin of the (6, E) edges from x, as far as no row of W
    blocks them, whether it is unbounded, which edge, the row that blocks it), or
    (None, False, None, None) when none ends farther than x."""
    along = wrenches @ edges  # (k, E)
    # The face's own rows have w·d = 0 up to rounding, which must not block a step
    blocked = along > ASCENT_BLOCK_TOL * np.sqrt(np.einsum("ij,ij->j", edges, edges))
    steps = np.full(along.shape, np.inf)
    np.divide(np.maximum(slack, 0.0)[:, None], along, out=steps, where=blocked)
    blocker = np.argmin(steps, axis=0)  # (E,)
    step = steps[blocker, np.arange(steps.shape[1])]
    if step.max() == np.inf:  # P is unbounded along this edge: W d <= 0, the origin is not inside
        k = int(np.argmax(step))
        return edges[:, k], True, k, int(blocker[k])
    ends = x[:, None] + step * edges
    far = np.einsum("ij,ij->j", ends, ends)
    k = int(np.argmax(far))
    if far[k] <= (x @ x) * (1 + 1e-12):
        return None, False, None, None
    return ends[:, k], False, k, int(blocker[k])
