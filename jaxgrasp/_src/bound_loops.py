"""Frictional Algorithm 2's support bounds over many candidates, compiled (numba).

The bound on replacing contact j of a grasp by point c is min_u max(rest_j(u), h_c(u)) over
unit directions u, where h_c(u) = max_e w_ce·u is the support of the point's m cone-edge
wrenches and rest_j(u) that of the grasp without contact j (alg2_hull explains why it bounds
the quality). These loops compute it for many candidates, and the direction where it is reached
for a few, LANES candidates at a time: their wrenches are gathered coordinate by coordinate,
so that each product runs over the lanes as one vector operation.

Each support product is w_0 u_0 followed by fused multiply-adds of the other five coordinates
in order (llvm.fma, exactly rounded on any CPU). That is the arithmetic of XLA's CPU dot on
this machine, which computed these bounds before: the loops gave the same numbers bit for bit
(float32 and float64) on every bound of ten W6 restarts, so the search takes the same swaps.
Frictional Algorithm 2 uses them for its exact bounds and its deciding directions.

Its float32 first pass over every candidate, whose bounds are only ceilings (raised by a
margin, so that any rounding will do), uses the polygon form of a contact's wrenches instead:
the m edges of a linearised cone map to w_e = o + cos θ_e a + sin θ_e b (θ_e = 2πe/m, a planar
m-gon, `polygon_facets.polygon_form`), so w_e·u = o·u + cos θ_e a·u + sin θ_e b·u, three products a
direction rather than m (`polygon_bounds`). Written out for up to eight edges, one
step of it is a single loop over the lanes: on the YCB drill's 8,000 candidates and 64
directions it took 0.42 ms against 1.0 for the XLA kernel it replaced and 1.6 for `bounds`
(session 29, one core, the same minute).
"""

from __future__ import annotations

import numba
import numpy as np
from llvmlite import ir
from numba.extending import intrinsic

# Sizes here rather than in sizes.py: numba compiles them into the loops, and its cache of the
# compiled loops is renewed when this file changes, not when another does.
# Candidates a step: their gathered (6, m, LANES) wrenches stay in the L1 cache (12 KB in
# float32 with 8 edges), while each product over the lanes is a few vector operations. With 32,
# 64 and 128 lanes, the YCB drill's recorded float32 first passes took 1.43, 1.15 and 1.10 ms in
# these loops, its float64 exact blocks 0.19, 0.19 and 0.21 ms (session 28, one core).
LANES = 64
# Directions between two checks of whether the rest can still lower a block's bounds.
CHECK_EVERY = 16
# The columns polygon_bounds lowers in one pass over the directions (more are taken in further
# passes); the cone edges it writes out are polygon_facets.POLYGON_TERMS.
POLYGON_COLUMNS = 4


@intrinsic
def _fma(typingctx, a, b, c):
    """a * b + c rounded once (llvm.fma), in the type of a."""
    signature = a(a, a, a)

    def codegen(context, builder, sig, args):
        kind = context.get_value_type(sig.return_type)
        fma = builder.module.declare_intrinsic(
            "llvm.fma", [kind], ir.FunctionType(kind, [kind, kind, kind])
        )
        return builder.call(fma, args)

    return signature, codegen


@numba.njit(cache=True)
def _gather(table, points, start, count, block):
    """block[k, e, t] = table[points[start + t], e, k] for t < count, and the first point's
    wrenches in the lanes after (their results are not read)."""
    for t in range(block.shape[2]):
        i = points[start + t] if t < count else points[start]
        for e in range(table.shape[1]):
            for k in range(6):
                block[k, e, t] = table[i, e, k]


@numba.njit(cache=True)
def _supports(block, directions, u, support):
    """support[t] = max_e block[:, e, t]·directions[u] over the lanes."""
    lanes = np.uint64(block.shape[2])  # unsigned: indexing without wraparound, so it vectorises
    u0, u1, u2 = directions[u, 0], directions[u, 1], directions[u, 2]
    u3, u4, u5 = directions[u, 3], directions[u, 4], directions[u, 5]
    for t in range(lanes):
        support[t] = -np.inf
    for e in range(block.shape[1]):
        for t in range(lanes):
            v = block[0, e, t] * u0
            v = _fma(block[1, e, t], u1, v)
            v = _fma(block[2, e, t], u2, v)
            v = _fma(block[3, e, t], u3, v)
            v = _fma(block[4, e, t], u4, v)
            v = _fma(block[5, e, t], u5, v)
            support[t] = v if v > support[t] else support[t]


@numba.njit(cache=True)
def _highest(low, count):
    """The highest of the first `count` lanes' values in (J, LANES) low."""
    top = -np.inf
    for j in range(low.shape[0]):
        for t in range(count):
            top = max(top, low[j, t])
    return top


@numba.njit(cache=True)
def _lower(low, rest, u, support):
    """low[j, t] = min(low[j, t], max(rest[j, u], support[t])) over the lanes."""
    lanes = np.uint64(low.shape[1])
    for j in range(low.shape[0]):
        r = rest[j, u]
        for t in range(lanes):
            value = r if r > support[t] else support[t]
            low[j, t] = value if value < low[j, t] else low[j, t]


@numba.njit(cache=True)
def _lower_where(low, where, rest, u, support):
    """_lower, and where[j, t] = u where it lowers low[j, t] (strictly: a tie keeps the
    earlier direction)."""
    lanes = np.uint64(low.shape[1])
    for j in range(low.shape[0]):
        r = rest[j, u]
        for t in range(lanes):
            value = r if r > support[t] else support[t]
            if value < low[j, t]:
                low[j, t] = value
                where[j, t] = u


@numba.njit(cache=True)
def _scan(table, points, directions, rest, least, out, out_where):
    """out[c, j] = min_u max(rest[j, u], h_c(u)) for each point, and, where out_where has rows,
    out_where[c, j] the first direction that reaches it (bounds' and deciding's loop)."""
    n_points, columns = len(points), rest.shape[0]
    track = out_where.shape[0] > 0
    block = np.empty((6, table.shape[1], LANES), table.dtype)
    support = np.empty(LANES, table.dtype)
    low = np.empty((columns, LANES), table.dtype)
    where = np.zeros((columns, LANES), np.int64)
    for start in range(0, n_points, LANES):
        count = min(LANES, n_points - start)
        _gather(table, points, start, count, block)
        low[:] = np.inf
        where[:] = 0
        for u in range(directions.shape[0]):
            if u % CHECK_EVERY == 0 and least[u] >= _highest(low, count):
                break
            _supports(block, directions, u, support)
            if track:
                _lower_where(low, where, rest, u, support)
            else:
                _lower(low, rest, u, support)
        for t in range(count):
            for j in range(columns):
                out[start + t, j] = low[j, t]
                if track:
                    out_where[start + t, j] = where[j, t]


@numba.njit(cache=True)
def bounds(table, points, directions, rest, least):
    """(C, J) min_u max(rest[j, u], h_c(u)) for each of the (C,) points, in the table's dtype.

    Args:
      table: (N, m, 6) wrenches; points: (C,) int64 indices into it; directions: (U, 6) unit,
      and rest: (J, U) the rests' supports on them, both in the table's dtype; least: (U,)
      nondecreasing values with least[u] <= min_j rest[j, u], or -inf throughout.
    A block of candidates stops at direction u once every bound of it is at or below least[u]:
    max(rest_j(v), h_c(v)) >= least[v] >= least[u] for every later v, so none could lower it,
    and the bounds are the minima over every direction all the same.
    """
    out = np.empty((len(points), rest.shape[0]), table.dtype)
    _scan(table, points, directions, rest, least, out, np.zeros((0, 0), np.int64))
    return out


@numba.njit(cache=True)
def deciding(table, points, directions, rest, least):
    """(S, J) for each of the (S,) points and each column j, the index of the first direction
    where max(rest[j, u], h_c(u)) is least (arguments as `bounds`'). Stopping a block as
    `bounds` does changes no index: a later direction's value is at least the minimum, and a tie
    does not replace the earlier one."""
    low = np.empty((len(points), rest.shape[0]), table.dtype)
    where = np.empty((len(points), rest.shape[0]), np.int64)
    _scan(table, points, directions, rest, least, low, where)
    return where


@numba.njit(cache=True)
def polygon_bounds(polygons, terms, points, directions, rest, least):
    """(C, J) min_u max(rest[j, u], h_c(u)) for each of the (C,) points, h_c(u) from the
    polygon form (polygon_facets.polygon_form's arrays, float32, eight terms; directions (U, 6),
    rest (J, U) and least (U,) float32 too, least as `bounds` takes it, and a block stops as
    there).

    Per block of LANES points and POLYGON_COLUMNS columns, each direction is one loop over the
    lanes: o·u, a·u and b·u, the eight terms' maximum, and the columns' minima. Every value of
    it lives in registers, so LLVM vectorises it whole; split in two loops it took twice as long.
    """
    n_points, columns = len(points), rest.shape[0]
    out = np.empty((n_points, columns), polygons.dtype)
    block = np.empty((18, LANES), polygons.dtype)
    low = np.empty((POLYGON_COLUMNS, LANES), polygons.dtype)
    c0, c1, c2, c3 = terms[0, 0], terms[1, 0], terms[2, 0], terms[3, 0]
    c4, c5, c6, c7 = terms[4, 0], terms[5, 0], terms[6, 0], terms[7, 0]
    s0, s1, s2, s3 = terms[0, 1], terms[1, 1], terms[2, 1], terms[3, 1]
    s4, s5, s6, s7 = terms[4, 1], terms[5, 1], terms[6, 1], terms[7, 1]
    lanes = np.uint64(LANES)
    for start in range(0, n_points, LANES):
        count = min(LANES, n_points - start)
        for t in range(LANES):  # the lanes after the last point repeat the first
            i = points[start + t] if t < count else points[start]
            for r in range(3):
                for k in range(6):
                    block[6 * r + k, t] = polygons[i, r, k]
        for first in range(0, columns, POLYGON_COLUMNS):
            low[:] = np.inf
            for u in range(directions.shape[0]):
                # (the lanes after the last point and a group's columns after the last repeat
                # others, so every lane and column of low may be read)
                if u % CHECK_EVERY == 0 and least[u] >= np.max(low):
                    break
                u0, u1, u2 = directions[u, 0], directions[u, 1], directions[u, 2]
                u3, u4, u5 = directions[u, 3], directions[u, 4], directions[u, 5]
                # a group past the last column repeats it (its minima are not read)
                r0 = rest[min(first, columns - 1), u]
                r1 = rest[min(first + 1, columns - 1), u]
                r2 = rest[min(first + 2, columns - 1), u]
                r3 = rest[min(first + 3, columns - 1), u]
                for t in range(lanes):
                    # o·u, a·u, b·u, written out as in cone_screen too: a function
                    # shared by the two files would go stale in numba's cache, which
                    # is renewed only when the caller's own file changes
                    a = block[0, t] * u0 + block[1, t] * u1 + block[2, t] * u2
                    a += block[3, t] * u3 + block[4, t] * u4 + block[5, t] * u5
                    b = block[6, t] * u0 + block[7, t] * u1 + block[8, t] * u2
                    b += block[9, t] * u3 + block[10, t] * u4 + block[11, t] * u5
                    g = block[12, t] * u0 + block[13, t] * u1 + block[14, t] * u2
                    g += block[15, t] * u3 + block[16, t] * u4 + block[17, t] * u5
                    first_four = max(
                        max(c0 * b + s0 * g, c1 * b + s1 * g), max(c2 * b + s2 * g, c3 * b + s3 * g)
                    )
                    last_four = max(
                        max(c4 * b + s4 * g, c5 * b + s5 * g), max(c6 * b + s6 * g, c7 * b + s7 * g)
                    )
                    h = a + max(first_four, last_four)
                    low[0, t] = min(low[0, t], max(r0, h))
                    low[1, t] = min(low[1, t], max(r1, h))
                    low[2, t] = min(low[2, t], max(r2, h))
                    low[3, t] = min(low[3, t], max(r3, h))
            for t in range(count):
                for j in range(first, min(first + POLYGON_COLUMNS, columns)):
                    out[start + t, j] = low[j - first, t]
    return out


@numba.njit(cache=True)
def polygon_supports(polygon_rows, terms, direction):
    """(N,) h_c(u) = max_e w_ce·u of every point c on one (6,) direction u, from the polygon
    form with its coordinates as rows ((18, N) float32: o, a, b of polygon_form, transposed),
    in float32: frictional Algorithm 2's classification of every point against F_Q (Ω_C).

    Rows, so that the loop over the points reads each coordinate contiguously and LLVM
    vectorises it whole: 0.025 ms on the YCB drill's 16,382 points, against 0.25-0.31 for the
    float64 product with the (6, N m) edge wrenches and its maximum over the edges that it
    replaced (the same process, one core), whose 6 MB also left the cache each iteration."""
    n_points = polygon_rows.shape[1]
    out = np.empty(n_points, polygon_rows.dtype)
    u0, u1, u2 = direction[0], direction[1], direction[2]
    u3, u4, u5 = direction[3], direction[4], direction[5]
    c0, c1, c2, c3 = terms[0, 0], terms[1, 0], terms[2, 0], terms[3, 0]
    c4, c5, c6, c7 = terms[4, 0], terms[5, 0], terms[6, 0], terms[7, 0]
    s0, s1, s2, s3 = terms[0, 1], terms[1, 1], terms[2, 1], terms[3, 1]
    s4, s5, s6, s7 = terms[4, 1], terms[5, 1], terms[6, 1], terms[7, 1]
    p = polygon_rows
    for i in range(n_points):
        a = p[0, i] * u0 + p[1, i] * u1 + p[2, i] * u2 + p[3, i] * u3 + p[4, i] * u4 + p[5, i] * u5
        b = p[6, i] * u0 + p[7, i] * u1 + p[8, i] * u2 + p[9, i] * u3 + p[10, i] * u4
        b += p[11, i] * u5
        g = p[12, i] * u0 + p[13, i] * u1 + p[14, i] * u2 + p[15, i] * u3 + p[16, i] * u4
        g += p[17, i] * u5
        first_four = max(
            max(c0 * b + s0 * g, c1 * b + s1 * g), max(c2 * b + s2 * g, c3 * b + s3 * g)
        )
        last_four = max(
            max(c4 * b + s4 * g, c5 * b + s5 * g), max(c6 * b + s6 * g, c7 * b + s7 * g)
        )
        out[i] = a + max(first_four, last_four)
    return out
