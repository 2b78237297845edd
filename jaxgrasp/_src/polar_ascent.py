"""A cheap proof that a wrench set's largest ball is small: a local ascent in its polar.

Any unit u bounds the largest-ball quality of CH(W) from above, Q(W) <= h_W(u) = max_i u·w_i.
Frictional Algorithm 2 tries candidates in order of such a bound, and most of those it tries
lose: their quality is at most the best one found. A direction with h_W(u) <= that quality
proves it without a hull (a Qhull run costs 1.3–1.9 ms in 6-D; a walk here about 0.02 ms).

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
errs: whatever the walk, the direction it returns has its support computed from W, and it is
returned only when that support is at most the target.

An edge no row of W blocks means P is unbounded: the origin is not inside CH(W), and the edge
direction d has W d <= 0, a quality of 0.

The walk is compiled (numba), as loops over the rows and the six coordinates: its steps are
dozens of operations on a few 6-vectors and 32 rows, and written with NumPy arrays the calls'
overhead was most of its time (0.48-0.58 ms a walk, against 0.015-0.018, on the walks
recorded from frictional Algorithm 2 on the knight and the YCB drill, which it proves alike).
The 6x6 solves are written out too (Gauss-Jordan), which keeps LAPACK out of the compiled code.
It is compiled once per machine, on first use (about 15 s; numba keeps it beside this file, or
in its user cache where that is read-only); a process then loads it in about 0.5 s.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from jaxgrasp._src.tolerances import ASCENT_ACTIVE_TOL, ASCENT_BLOCK_TOL, ASCENT_FACE_RTOL

# Steps per walk at most (the walks that succeed take 1–4).
ASCENT_STEPS = 12

# A step's outcome: no edge ends farther, an end (a point of P), an unbounded edge.
_NONE, _END, _FREE = 0, 1, 2


def short_direction(wrenches, start, target, trace=None):
    """A unit direction u with h_W(u) <= target, or None when the ascent from `start` finds
    none.

    Args:
      wrenches: (k, 6) W; start: (6,) a unit direction to start from (frictional Algorithm 2
        starts from the direction held on which W's support is least); target: the support to
        reach (positive); trace: for tests, a (2,) int64 array the walk fills: the most rows
        active at a vertex it stepped from, and whether its first step went both ways along a
        direction inside a face (1) or not.

    One start proves most losing candidates (82–94 % in session 20). Frictional Algorithm 2
    gives a candidate whose first walk fails up to sizes.WALK_STARTS - 1 more, from other
    regions of the sphere: compiled, a winner's failed walks cost 0.02 ms each against its
    hull's 2.3 ms (in NumPy, extra starts had made the whole slower).
    """
    found, u = _walk(
        np.ascontiguousarray(wrenches, dtype=np.float64),
        np.ascontiguousarray(start, dtype=np.float64),
        float(target),
        np.zeros(2, np.int64) if trace is None else trace,
    )
    return u if found else None


@numba.njit(cache=True)
def _walk(wrenches, start, target, trace):
    """The walk from one start: (whether it found u, u)."""
    rows = len(wrenches)
    wx = np.empty(rows)
    h = _times(wrenches, start, wx)
    x = np.empty(6)
    if h <= target:
        for c in range(6):
            x[c] = start[c]
        return True, x
    for c in range(6):
        x[c] = start[c] / h
    for i in range(rows):
        wx[i] /= h
    norms2 = np.empty(rows)
    for i in range(rows):
        norms2[i] = _dot(wrenches[i], wrenches[i])
    seen = np.zeros(rows, np.bool_)
    projector = np.zeros((6, 6))  # onto the face's span
    span = np.zeros((6, 6))  # its orthonormal rows, the first `size`
    basis = np.zeros(6, np.int64)  # the rows of W that made them: the first vertex's basis
    slack = np.empty(rows)
    size = 0
    for step in range(ASCENT_STEPS):
        for i in range(rows):
            slack[i] = 1.0 - wx[i]
        if size < 6:
            size = _grow(wrenches, norms2, slack, seen, projector, span, basis, size)
        if size < 6:
            status = _face_step(wrenches, slack, x, projector, span, size, trace, step)
        else:
            active = 0
            for i in range(rows):
                active += slack[i] <= ASCENT_ACTIVE_TOL
            trace[0] = max(trace[0], active)
            status = _vertex_step(wrenches, slack, x, basis)
        if status == _NONE:
            return False, x  # no edge leads farther: a local maximum (or hidden edges)
        norm = math.sqrt(_dot(x, x))
        # the next step's slack, and h_W(x / |x|) = max(W x) / |x|
        if status == _END and _times(wrenches, x, wx) > target * norm * (1 + 1e-12):
            continue
        for c in range(6):
            x[c] /= norm  # (an unbounded edge: its direction)
        return _times(wrenches, x, wx) <= target, x  # the direction's own support decides
    return False, x


@numba.njit(cache=True)
def _dot(a, b):
    s = 0.0
    for c in range(6):
        s += a[c] * b[c]
    return s


@numba.njit(cache=True)
def _times(wrenches, x, out):
    """W x into out (k,); returns its maximum."""
    top = -np.inf
    for i in range(len(wrenches)):
        out[i] = _dot(wrenches[i], x)
        top = max(top, out[i])
    return top


@numba.njit(cache=True)
def _grow(wrenches, norms2, slack, seen, projector, span, basis, size):
    """Adds the newly tight rows that leave the face's span to it, the largest remainder first,
    updating projector, span and basis in place. Returns the new size of the span."""
    new = np.empty(len(slack), np.int64)
    count = 0
    for i in range(len(slack)):
        if slack[i] <= ASCENT_ACTIVE_TOL:
            if not seen[i]:
                new[count] = i
                count += 1
            seen[i] = True
    if count == 0:
        return size
    rests = np.empty((count, 6))
    n2 = np.empty(count)
    floor = np.empty(count)
    for a in range(count):
        w = wrenches[new[a]]
        for c in range(6):
            s = 0.0
            for d in range(6):
                s += w[d] * projector[d, c]
            rests[a, c] = w[c] - s
        n2[a] = _dot(rests[a], rests[a])
        floor[a] = ASCENT_FACE_RTOL**2 * norms2[new[a]]
    while size < 6:
        i = 0
        for a in range(1, count):
            if n2[a] - floor[a] > n2[i] - floor[i]:
                i = a
        if n2[i] <= floor[i]:
            break
        scale = 1.0 / math.sqrt(n2[i])
        for c in range(6):
            span[size, c] = rests[i, c] * scale
        e = span[size]
        for c in range(6):
            for d in range(6):
                projector[c, d] += e[c] * e[d]
        basis[size] = new[i]
        size += 1
        floor[i] = np.inf
        for a in range(count):
            s = _dot(rests[a], e)
            for c in range(6):
                rests[a, c] -= s * e[c]
            n2[a] = _dot(rests[a], rests[a])
    return size


@numba.njit(cache=True)
def _face_step(wrenches, slack, x, projector, span, size, trace, step):
    """Moves x (in place) along its projection onto the face, which keeps the face's rows tight
    and takes it farther, or both ways along a direction in the face when x is normal to it.
    Returns the step's status."""
    d = np.empty(6)
    for c in range(6):
        d[c] = x[c] - _dot(projector[c], x)  # (the projector is symmetric)
    dd = _dot(d, d)
    if dd <= 1e-24 * _dot(x, x):
        if step == 0:
            trace[1] = 1
        edges = np.empty((6, 2))
        _inside(span, size, edges)
        status, _, _ = _step(wrenches, slack, x, edges)
        return status
    tol = ASCENT_BLOCK_TOL * math.sqrt(dd)
    reach = np.inf
    for i in range(len(wrenches)):
        along = _dot(wrenches[i], d)
        if along > tol:
            reach = min(reach, max(slack[i], 0.0) / along)
    if reach == np.inf:  # P is unbounded along d: W d <= 0, the origin is not inside
        for c in range(6):
            x[c] = d[c]
        return _FREE
    far = 0.0
    for c in range(6):
        far += (x[c] + reach * d[c]) * (x[c] + reach * d[c])
    if far <= _dot(x, x) * (1 + 1e-12):
        return _NONE
    for c in range(6):
        x[c] += reach * d[c]
    return _END


@numba.njit(cache=True)
def _inside(span, size, edges):
    """Into the columns of (6, 2) edges, ±v for a unit v orthogonal to the first `size` (< 6)
    orthonormal rows of span: the coordinate axis farthest from their span, less its part in it
    (twice, for rounding)."""
    axis, least = 0, np.inf
    for c in range(6):
        near = 0.0
        for r in range(size):
            near += span[r, c] * span[r, c]
        if near < least:
            axis, least = c, near
    v = np.zeros(6)
    v[axis] = 1.0
    for _ in range(2):
        for r in range(size):
            s = _dot(v, span[r])
            for c in range(6):
                v[c] -= s * span[r, c]
    scale = 1.0 / math.sqrt(_dot(v, v))
    for c in range(6):
        edges[c, 0], edges[c, 1] = v[c] * scale, -v[c] * scale


@numba.njit(cache=True)
def _vertex_step(wrenches, slack, x, basis):
    """Moves x (in place) from a vertex to the farthest end of the edges that leave `basis`
    (six tight rows), whose list is then pivoted to the new vertex's: the blocking row replaces
    the one whose edge was taken. Returns the step's status.

    At a degenerate vertex (more than six active rows, such as one contact's m coplanar
    wrenches) another active row can block every edge of the basis at once; the walk then
    stops there. (Trying the bases that swap a blocking row in, up to four, proved no loser
    more in 2,610 recorded walks of W2, W5 and W6, and took 2-5 % of an iteration.)"""
    edges = np.empty((6, 6))  # column k keeps every basis row tight but row k
    if not _negated_inverse(wrenches, basis, edges):
        return _NONE  # (the pivots keep the basis independent; rounding might not)
    status, k, blocker = _step(wrenches, slack, x, edges)
    if status != _NONE:
        basis[k] = blocker
    return status


@numba.njit(cache=True)
def _negated_inverse(wrenches, basis, out):
    """-B^-1 into out, B the (6, 6) rows `basis` of W, by Gauss-Jordan elimination with
    partial pivoting; False when a pivot is 0."""
    a = np.empty((6, 6))
    for r in range(6):
        for c in range(6):
            a[r, c] = wrenches[basis[r], c]
            out[r, c] = -1.0 if r == c else 0.0
    for c in range(6):
        p = c
        for r in range(c + 1, 6):
            if abs(a[r, c]) > abs(a[p, c]):
                p = r
        if a[p, c] == 0.0:
            return False
        for k in range(6):
            a[c, k], a[p, k] = a[p, k], a[c, k]
            out[c, k], out[p, k] = out[p, k], out[c, k]
        pivot = a[c, c]
        for k in range(6):
            a[c, k] /= pivot
            out[c, k] /= pivot
        for r in range(6):
            f = a[r, c]
            if r != c and f != 0.0:
                for k in range(6):
                    a[r, k] -= f * a[c, k]
                    out[r, k] -= f * out[c, k]
    return True


@numba.njit(cache=True)
def _step(wrenches, slack, x, edges):
    """Moves x (in place) to the end farthest from the origin of the (6, E) edges from it, each
    as far as no row of W blocks it; to the edge itself when no row blocks it (P is unbounded
    there: the origin is not inside). Returns (status, which edge, the row that blocks it);
    _NONE, and x unmoved, when no edge ends farther than x."""
    far, best, blocker = _dot(x, x) * (1 + 1e-12), -1, -1
    reaches = np.empty(edges.shape[1])
    for k in range(edges.shape[1]):
        norm2 = 0.0
        for c in range(6):
            norm2 += edges[c, k] * edges[c, k]
        # The face's own rows have w·d = 0 up to rounding, which must not block a step
        tol = ASCENT_BLOCK_TOL * math.sqrt(norm2)
        reach, by = np.inf, 0
        for i in range(len(wrenches)):
            along = 0.0
            for c in range(6):
                along += wrenches[i, c] * edges[c, k]
            if along > tol:
                s = max(slack[i], 0.0) / along
                if s < reach:
                    reach, by = s, i
        if reach == np.inf:
            for c in range(6):
                x[c] = edges[c, k]
            return _FREE, k, by
        distance = 0.0
        for c in range(6):
            end = x[c] + reach * edges[c, k]
            distance += end * end
        reaches[k] = reach
        if distance > far:
            far, best, blocker = distance, k, by
    if best < 0:
        return _NONE, -1, -1
    for c in range(6):
        x[c] += reaches[best] * edges[c, best]
    return _END, best, blocker
