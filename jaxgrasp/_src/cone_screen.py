"""Algorithm 1's screen of every point against a few facets of cone(S), and its classes of
the points left against all of them, compiled (numba).

A frictional contact completes S when one of its wrenches lies strictly inside C2 = -int
cone(S), and lies in C1 when all of them are in cone(S); both hold against every subset of
cone(S)'s facets when they hold against all. So `alg1` screens every point against
CONE_SCREEN_FACETS of the facets, each test loosened by a slack, and classifies only the points
left against all of them: `classes`, the same loop over every facet, decides each mask in
float32 where the value that decides it lies further than the rounding from CLASSIFY_TOL, and
leaves the rest (S's own points, a few beside them) to the exact XLA kernel. The same masks.

The screen reads the polygon form of the object's wrenches (`contact.polygon_wrenches`:
w_e = o + cos θ_e a + sin θ_e b), in float32: a facet normal's products with a point's m
wrenches are three products and m multiply-adds, LANES points at a time, every value of a lane
in registers. The slack adds the float32 rounding (F32_BOUND_RTOL of the largest wrench, as
frictional Algorithm 2's float32 bounds have it) to CONE_SCREEN_SLACK, so the screen stays a
necessary condition of the exact test and changes no result. Against 32 facets it took
0.69-0.82 ms on the YCB drill (16,382 points, 8 edges) and 0.19 on the knight (4,750), against
3.2-3.4 and 1.0 for the XLA screen, which built each block's wrenches from its points and
normals (session 29, one core, the same process; the form itself takes 25 ms at 62,500 points).
"""

from __future__ import annotations

import typing

import numba
import numpy as np

from jaxgrasp._src.contact import polygon_wrenches
from jaxgrasp._src.polygon_facets import POLYGON_TERMS, polygon_terms
from jaxgrasp._src.sizes import WRENCH_BLOCK
from jaxgrasp._src.tolerances import CLASSIFY_TOL, CONE_SCREEN_SLACK, F32_BOUND_RTOL

# Points a step: one vector of float32 lanes, so that the eight edges' running minima and the
# running maximum of a step all stay in registers.
LANES = 16


class ScreenForm(typing.NamedTuple):
    """The polygon form of an object's wrenches for the screen: (18, N') float32 coordinates
    (o, a, b of each point, point-major along the columns, padded to whole steps of LANES by
    repeating the last point), the (8, 2) terms, the number of points and the float32 slack."""

    coordinates: np.ndarray
    terms: np.ndarray
    n_points: int
    rounding: float


def screen_form(obj, model):
    """ScreenForm of an object's wrenches under a model, from its points and normals
    (contact.polygon_wrenches: no (N, m, 6) table, and no fit; without friction a = b = 0), or
    None where the model has more than polygon_facets.POLYGON_TERMS cone edges.

    Built WRENCH_BLOCK points at a time: the float64 form of all points at once, with NumPy's
    temporaries of its cross products, had held about 115 MiB more at 330k points than the
    float32 coordinates kept (and each row is computed alike, whatever the rows around it)."""
    edges = model.wrenches_per_contact
    if edges > POLYGON_TERMS:
        return None
    n_points = obj.n_points
    columns = n_points + (-n_points % LANES)
    coordinates = np.empty((18, columns), np.float32)
    scale = 0.0  # >= every |w_e|: the largest |o| + |a| + |b|
    for start in range(0, n_points, WRENCH_BLOCK):
        rows = slice(start, min(start + WRENCH_BLOCK, n_points))
        polygons = polygon_wrenches(
            obj.points[rows], obj.normals[rows], obj.center, obj.torque_scale, model
        )
        scale = max(scale, float(np.max(np.sum(np.linalg.norm(polygons, axis=-1), axis=-1))))
        coordinates[:, rows] = polygons.reshape(-1, 18).T
    coordinates[:, n_points:] = coordinates[:, n_points - 1 : n_points]  # whole steps of LANES
    return ScreenForm(coordinates, polygon_terms(edges), n_points, F32_BOUND_RTOL * scale)


def screen(form, normals):
    """(N,) bool: the points that may be in C1 or complete S against the (F, 6) unit facet
    normals of cone(S) (a_f·s <= 0 for s in S): every wrench within the slack of cone(S), or
    one whose products with every normal exceed CLASSIFY_TOL less the slack."""
    slack = CONE_SCREEN_SLACK + form.rounding
    highest, best, _ = _extremes(form, normals, None)
    return (highest < CLASSIFY_TOL + slack) | (best > CLASSIFY_TOL - slack)


def classes(form, normals, rows):
    """Algorithm 1's classes of the points `rows` (R,) against all the (F, 6) facet normals of
    cone(S), decided in float32 where its rounding cannot change them: (c1, c2_any, c2_all,
    sure), each (R,) bool, the first three alg1._classify_cone's masks where `sure` (every
    value that decides them further than the rounding from CLASSIFY_TOL), to be computed
    exactly elsewhere where not (a point within 1e-5 of the largest wrench of the tolerance:
    rare). 0.02-0.69 ms for 72-11,061 points on the YCB drill, where the float64 XLA test takes
    0.24 ms a call of 512 points and 128 facets (timeit, one core)."""
    highest, best, worst = _extremes(form, normals, rows)
    margin = np.float32(form.rounding)
    sure = np.ones(len(rows), bool)
    for value in (highest, best, worst):
        sure &= np.abs(value - np.float32(CLASSIFY_TOL)) > margin
    return highest < CLASSIFY_TOL, best > CLASSIFY_TOL, worst > CLASSIFY_TOL, sure


def _extremes(form, normals, rows):
    """(highest, best, worst), each (R,) float32 for the points `rows`: max_{e,f} n_f·w_e,
    max_e min_f n_f·w_e and min_e min_f n_f·w_e over the (F, 6) normals (rows None: every
    point)."""
    every = rows is None
    rows = np.zeros(0, np.int64) if every else np.ascontiguousarray(rows, dtype=np.int64)
    n = form.n_points if every else len(rows)
    normals = np.ascontiguousarray(normals, dtype=np.float32)
    out = np.empty((3, n + (-n % LANES)), np.float32)
    _extremes_loop(form.coordinates, form.terms, normals, rows, n, every, out)
    return out[0, :n], out[1, :n], out[2, :n]


@numba.njit(cache=True)
def _extremes_loop(coordinates, terms, normals, rows, n, every, out):
    """_extremes' loop over n points, LANES a step (a step past the last row repeats its first),
    into out (3, n') with n' = n padded to whole steps; every: the points are the first n in
    order, read as slices, and rows is not read (the screen on the YCB drill: 0.59-0.61 ms,
    0.63-0.66 through rows)."""
    c0, c1, c2, c3 = terms[0, 0], terms[1, 0], terms[2, 0], terms[3, 0]
    c4, c5, c6, c7 = terms[4, 0], terms[5, 0], terms[6, 0], terms[7, 0]
    s0, s1, s2, s3 = terms[0, 1], terms[1, 1], terms[2, 1], terms[3, 1]
    s4, s5, s6, s7 = terms[4, 1], terms[5, 1], terms[6, 1], terms[7, 1]
    x = np.empty((18, LANES), coordinates.dtype)  # a step's points, copied: contiguous rows
    highest = np.empty(LANES, coordinates.dtype)
    least = np.empty((8, LANES), coordinates.dtype)  # per edge, its least product so far
    lanes = np.uint64(LANES)
    for start in range(0, n, LANES):
        if every:  # rows are 0, 1, ...: a slice (the form is padded to whole steps)
            x[:] = coordinates[:, start : start + LANES]
        else:
            for t in range(LANES):
                i = rows[start + t] if start + t < n else rows[start]
                for k in range(18):
                    x[k, t] = coordinates[k, i]
        highest[:] = -np.inf
        least[:] = np.inf
        for f in range(normals.shape[0]):
            u0, u1, u2 = normals[f, 0], normals[f, 1], normals[f, 2]
            u3, u4, u5 = normals[f, 3], normals[f, 4], normals[f, 5]
            for t in range(lanes):
                # o·u, a·u, b·u, written out as in bound_loops.polygon_bounds too: a function
                # shared by the two files would go stale in numba's cache, which
                # is renewed only when the caller's own file changes
                a = x[0, t] * u0 + x[1, t] * u1 + x[2, t] * u2
                a += x[3, t] * u3 + x[4, t] * u4 + x[5, t] * u5
                b = x[6, t] * u0 + x[7, t] * u1 + x[8, t] * u2
                b += x[9, t] * u3 + x[10, t] * u4 + x[11, t] * u5
                g = x[12, t] * u0 + x[13, t] * u1 + x[14, t] * u2
                g += x[15, t] * u3 + x[16, t] * u4 + x[17, t] * u5
                d0, d1 = a + c0 * b + s0 * g, a + c1 * b + s1 * g
                d2, d3 = a + c2 * b + s2 * g, a + c3 * b + s3 * g
                d4, d5 = a + c4 * b + s4 * g, a + c5 * b + s5 * g
                d6, d7 = a + c6 * b + s6 * g, a + c7 * b + s7 * g
                top = max(max(max(d0, d1), max(d2, d3)), max(max(d4, d5), max(d6, d7)))
                highest[t] = max(highest[t], top)
                least[0, t] = min(least[0, t], d0)
                least[1, t] = min(least[1, t], d1)
                least[2, t] = min(least[2, t], d2)
                least[3, t] = min(least[3, t], d3)
                least[4, t] = min(least[4, t], d4)
                least[5, t] = min(least[5, t], d5)
                least[6, t] = min(least[6, t], d6)
                least[7, t] = min(least[7, t], d7)
        for t in range(LANES):
            best, worst = least[0, t], least[0, t]
            for e in range(1, 8):
                best = max(best, least[e, t])
                worst = min(worst, least[e, t])
            out[0, start + t] = highest[t]
            out[1, start + t] = best
            out[2, start + t] = worst
