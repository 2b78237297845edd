"""Algorithm 2 for hulls that are not simplices: frictional contacts, or more than seven.

A candidate (replace contact j of F_Q by point c) changes m wrenches at once, so its hull must be
recomputed. A cheap bound prunes most of them: the largest ball of CH(W) fits under every
supporting hyperplane, so Q(W) <= h_W(u) = max_{w in W} u·w for any unit u. With each point's
support on about 1,000 directions computed in compiled loops (`bound_loops`), a candidate's bound
is min_u max(h_rest_j(u), h_c(u)). Candidates are tried in order of their bound, and Qhull runs
only while a bound can still beat the best exact quality found. Bounds over a few dozen directions
first rule out most candidates, and the full bound of the others is computed only as the search
reaches them. Most candidates tried lose, and most of those are proved to lose without a hull, by a
direction whose support is below the best quality (`polar_ascent`). The facets of each losing
candidate near the origin, or that direction, tighten the bounds of the next ones (cutting planes),
and the latest of them start the next iteration's; none of this changes a swap taken.

Three fingers are special: the two contacts left when one is replaced span only a hyperplane H0
of wrench space, where their support is 0 along both normals ±u0, so a candidate must straddle
H0 to give force closure at all. Those two directions join the bound's.
"""

from __future__ import annotations

import typing

import numba
import numpy as np

from jaxgrasp._src import bound_loops, polygon_facets, support_loops
from jaxgrasp._src.hull import ball_radius, closest_facet, estimate_hull, quality_hull
from jaxgrasp._src.polar_ascent import short_direction
from jaxgrasp._src.polygon_facets import three_contact_facets
from jaxgrasp._src.sizes import (
    BOUND_BLOCK,
    BOUND_FIRST_PASS,
    CARRIED_CUTS,
    CUT_BLOCK,
    CUTS_PER_HULL,
    DECIDING_SAMPLE,
    PREFILTER_DIRECTIONS,
    WALK_STARTS,
)
from jaxgrasp._src.tolerances import (
    BOUND_SLACK,
    CLASSIFY_TOL,
    CUT_RTOL,
    F32_BOUND_RTOL,
    IMPROVE_RTOL,
    RANK_RTOL,
    TIE_RTOL,
)


def _rest_directions(wrenches):
    """Bound directions from the wrenches of a grasp without one contact: the normals of their
    unmerged hull, or, when they span only a hyperplane H0 (two frictional contacts), H0's two
    unit normals ±u0: the rest has support 0 there, so a candidate's quality is at most
    min(h_c(u0), h_c(-u0)), and it must straddle H0 to give force closure at all."""
    _, s, vt = np.linalg.svd(wrenches, full_matrices=False)
    if s[-1] > RANK_RTOL * s[0]:
        rest = estimate_hull(wrenches)
        return None if rest is None else rest.equations[:, :6]
    if s[-2] > RANK_RTOL * s[0]:
        return np.stack([vt[-1], -vt[-1]])
    return None


def enumerates_rest_hulls(fingers, edges):
    """Whether the hulls without each contact come from polygon_facets (three contacts left, and
    up to its MAX_EDGES cone edges) rather than Qhull."""
    return fingers == 4 and 3 <= edges <= polygon_facets.MAX_EDGES


def _directions(table, grasp, facet_contacts, current_hull, cache=None):
    """Unit directions for the bound: the current hull's facet normals and those of the hull
    without each contact of F_Q (the facets a candidate must push out to win). Any unit vector
    gives a valid bound, so the second kind come from the cheaper unmerged hulls, and with four
    fingers (three contacts left) from `polygon_facets`, without Qhull.

    cache: a dict kept across iterations. After replacing contact j, the hull without j is the
    one the last iteration built, so each is looked up by the contacts left, in order."""
    keys = [tuple(np.delete(grasp, j)) for j in facet_contacts]
    fresh = {key: cache[key] for key in keys if cache is not None and key in cache}
    wanted = [key for key in keys if key not in fresh]
    if wanted and enumerates_rest_hulls(len(grasp), table.shape[1]):
        # an iteration's three-contact hulls in one call (0.05 ms each against 0.45 by Qhull)
        for key, rest in zip(wanted, three_contact_facets(table[np.array(wanted)])):
            if rest is not None:
                fresh[key] = rest
    for key in wanted:
        if key not in fresh:
            fresh[key] = _rest_directions(table[list(key)].reshape(-1, 6))
    normals = [current_hull.equations[:, :6]]
    normals += [fresh[key] for key in keys if fresh[key] is not None]
    if cache is not None:
        cache.clear()
        cache.update(fresh)
    # The hull without contact j keeps every facet of the current hull that avoids j's wrenches,
    # and Qhull's triangulation repeats the normal of a non-simplicial facet: drop repeats.
    normals = np.concatenate(normals)
    return normals[_first_of_each(np.round(normals, 9) + 0.0)]  # (+ 0.0: -0.0 is 0.0)


def _first_of_each(rows):
    """The index of each distinct row's first occurrence in (K, 6) `rows`, ascending (rows equal
    bit for bit are repeats): np.unique's return_index on the rows as bytes, sorted, in a
    compiled loop (0.39-0.41 ms for 2,900 rows with repeats, against 0.61 for a sort and
    comparisons written with NumPy)."""
    rows = np.ascontiguousarray(rows, dtype=np.float64)
    return _first_of_each_loop(rows, rows.view(np.int64))


@numba.njit(cache=True)
def _first_of_each_loop(rows, bits):
    """_first_of_each: the rows are sorted (stably) by a key that equal rows share, and in each
    run of one key, a row is a repeat when it equals an earlier row of the run bit for bit
    (two different rows may share a key)."""
    weights = np.sqrt(np.array([1.0, 2.0, 3.0, 5.0, 7.0, 11.0]))
    key = np.zeros(len(rows))
    for i in range(len(rows)):
        for c in range(6):
            key[i] += rows[i, c] * weights[c]
    by = np.argsort(key, kind="mergesort")  # stable: each run in index order
    keep = np.zeros(len(rows), np.bool_)
    start = 0
    while start < len(rows):
        end = start + 1
        while end < len(rows) and key[by[end]] == key[by[start]]:
            end += 1
        for a in range(start, end):
            repeat = False
            for b in range(start, a):
                same = True
                for c in range(6):
                    same &= bits[by[a], c] == bits[by[b], c]
                if same:
                    repeat = True
                    break
            keep[by[a]] = not repeat
        start = end
    return np.flatnonzero(keep)


def _short_max(values):
    """(C, ...) the maximum over a short axis 1 of (C, m, ...) values (one per cone edge, or
    per column of (C, J) bounds), as m - 1 elementwise maxima: the same numbers as
    np.max(values, axis=1), in a third to a tenth of its time (NumPy's reduction over a short
    axis is slow: 1.24 against 0.46 ms for 2,744 candidates' supports on 8 edges and 12
    directions, 1.27 against 0.64 ms for Ω_C on the YCB drill, 0.45 against 0.03 ms for the
    drill's 7,983 rows of four bounds). A few rows (a grasp's own contacts) are faster in
    np.max itself."""
    if len(values) < 32:
        return np.max(values, axis=1)
    out = values[:, 0].copy()
    for k in range(1, values.shape[1]):
        np.maximum(out, values[:, k], out=out)
    return out


def _supports(wrenches, directions):
    """(C, U) h_c(u) = max_i w_ci·u of (C, m, 6) wrenches on (U, 6) directions."""
    return _short_max((wrenches.reshape(-1, 6) @ directions.T).reshape(*wrenches.shape[:2], -1))


def _rest_support(own, directions, facet_contacts):
    """(J, U) rest_j(u): the support of the grasp's (n, m, 6) wrenches without contact
    facet_contacts[j], on (U, 6) directions (support_loops: one compiled call, 0.03 against
    0.15 ms a call as a dozen NumPy calls, profile_alg2.py on W2 "first")."""
    return support_loops.rest_supports(
        np.ascontiguousarray(own, dtype=np.float64),
        np.ascontiguousarray(directions, dtype=np.float64),
        np.asarray(facet_contacts, dtype=np.int64),
    )


class BoundTables(typing.NamedTuple):
    """The (N, m, 6) wrench table for the bounds: float64 for the exact ones, and float32 for
    the deciding directions and the first pass over every candidate, whose bounds are raised by
    `margin` so that they stay upper bounds on the exact ones. The first pass reads the
    table's polygon form (polygon_facets.polygon_form: (N, 3, 6) polygons and their (8, 2) terms),
    and Ω_C's classification the same with its coordinates as rows ((18, N) polygon_rows); a
    table not of that form has neither (all three None), and they read the tables."""

    exact: np.ndarray
    fast: np.ndarray
    polygons: np.ndarray | None
    terms: np.ndarray | None
    polygon_rows: np.ndarray | None
    margin: float


def bound_tables(table):
    """BoundTables of a NumPy (N, m, 6) table. The margin: float32 rounds each wrench, each
    direction and each of the six products and sums by at most 2^-24 relative, so a support
    moves by less than 1e-6 |w|; in the polygon form o, a and b have |o| <= |w| and |a|, |b| <=
    2 |w| (means of the edges, weighted by 1, 2 cos θ_e and 2 sin θ_e over m), and its three
    products and the terms' two multiply-adds move a support by less than 4e-6 |w|.
    F32_BOUND_RTOL |w| is 1e-5 |w|."""
    table = np.ascontiguousarray(table, dtype=np.float64)
    scale = float(np.max(np.linalg.norm(table, axis=-1)))
    polygons, terms = polygon_facets.polygon_form(table) or (None, None)
    rows = None if polygons is None else np.ascontiguousarray(polygons.reshape(-1, 18).T)
    fast = table.astype(np.float32)
    return BoundTables(table, fast, polygons, terms, rows, F32_BOUND_RTOL * scale)


def _beyond(tables, plane):
    """(N,) whether each point has a wrench beyond the hyperplane `plane` (7,) by more than
    CLASSIFY_TOL: Ω_C, for F_Q's plane.

    In float32 on the polygon form (bound_loops.polygon_supports), where its rounding (under
    the margin, as bound_tables says) cannot change the answer, and in float64 on the table
    for the few points where it could (the grasp's own contacts on F_Q among them). Those
    products may round otherwise than the BLAS product over the whole table that classified
    every point before: they can differ only for a point within 1e-16 of the tolerance."""
    if tables.polygon_rows is None:
        return _heights(tables.exact, plane) > CLASSIFY_TOL
    direction = plane[:6].astype(np.float32)
    heights = bound_loops.polygon_supports(tables.polygon_rows, tables.terms, direction)
    heights = heights.astype(float) + plane[6]
    beyond = heights > CLASSIFY_TOL
    unsure = np.flatnonzero(np.abs(heights - CLASSIFY_TOL) <= tables.margin)
    beyond[unsure] = _heights(tables.exact[unsure], plane) > CLASSIFY_TOL
    return beyond


def _heights(wrenches, plane):
    """(C,) the height max_e e·w_ce + d above the hyperplane (e, d) (7,) of (C, m, 6) wrenches."""
    return _short_max((wrenches.reshape(-1, 6) @ plane[:6]).reshape(wrenches.shape[:2])) + plane[6]


def _in_precision(table_j, directions, rest):
    """The directions, the rests' supports and their least per direction in the table's
    precision, as bound_loops takes them: the least is -inf throughout unless it is
    nondecreasing (directions in ascending order of their least rest support, as the exact
    blocks get them), where the loops may stop early."""
    directions = np.ascontiguousarray(directions, dtype=table_j.dtype)
    rest = np.ascontiguousarray(rest, dtype=table_j.dtype)
    least = np.min(rest, axis=0) if rest.shape[1] else np.zeros(0, table_j.dtype)
    if np.any(least[1:] < least[:-1]):
        least = np.full_like(least, -np.inf)
    return directions, rest, least


def _exact_bounds(table_j, candidates, directions, rest):
    """(C, J) min_u max(rest_j(u), h_c(u)) over the (U, 6) directions for candidates (C,)
    point indices, as NumPy float64, in the table's precision (bound_loops.bounds): the exact
    blocks, on the float64 table. Directions in ascending order of their least rest support let
    a block of candidates stop where the rest cannot lower its bounds: 29 % of an exact block's
    directions with four fingers on the knight, 25 % on the YCB drill, 4 % with three fingers
    (measured with the XLA kernel before, which stopped a chunk of 64 directions by the same
    rule)."""
    directions, rest, least = _in_precision(table_j, directions, rest)
    points = np.asarray(candidates, dtype=np.int64)
    return bound_loops.bounds(table_j, points, directions, rest, least).astype(float)


def _first_pass(tables, candidates, directions, rest):
    """The first pass over every candidate: (C, J) float32 bounds over a few (K, 6)
    directions, as NumPy float64, from the polygon form (bound_loops.polygon_bounds), or from
    the float32 table where there is none (bound_loops.bounds). Before the margin. Directions
    in ascending order of their least rest support let a block stop early, as the exact
    blocks do."""
    points = np.asarray(candidates, dtype=np.int64)
    directions, rest, least = _in_precision(tables.fast, directions, rest)
    if tables.polygons is None:
        out = bound_loops.bounds(tables.fast, points, directions, rest, least)
    else:
        out = bound_loops.polygon_bounds(
            tables.polygons, tables.terms, points, directions, rest, least
        )
    return out.astype(float)


def _deciding_directions(tables, candidates, rows, directions, rest, count, order):
    """The `count` directions that most often give the bound (are the argmin) for a sample of
    DECIDING_SAMPLE of the candidates `rows`, evenly spread, in index order.

    Where the bound is decided varies little between candidates beyond one facet: on the YCB
    drill with four fingers, 64 directions so chosen leave a few hundred candidates whose
    bound over them reaches the exact top bound; the 256 of least rest support (the choice
    before) left thousands. Counted in float32 (bound_loops.deciding), over the directions in
    `order` (ascending least rest support, so that the loop may stop early), ties in count to
    the lower index: any subset of the directions gives ceilings, so rounding may pick others
    but changes no result; in NumPy the sample's supports took 2.4 ms of a 31 ms W2 iteration.
    """
    pick = candidates[rows[np.linspace(0, len(rows) - 1, DECIDING_SAMPLE).astype(np.int64)]]
    ordered, rest_ordered, least = _in_precision(tables.fast, directions[order], rest[:, order])
    where = bound_loops.deciding(tables.fast, pick.astype(np.int64), ordered, rest_ordered, least)
    counts = np.bincount(order[where.ravel()], minlength=len(directions))
    return np.sort(np.argsort(-counts, kind="stable")[:count])


def candidate_bounds(
    tables, own, candidates, candidate_wrenches, facet_contacts, directions, threshold, rest=None
):
    """The candidates that may beat `threshold`, upper bounds on their bounds, and the means
    to make those exact.

    The bound on the quality of the grasp with contact facet_contacts[j] replaced by
    candidates[c] is min_u max(rest_j(u), h_c(u)) over every direction (the "exact" bound; the
    search tries candidates in its order). Any subset of the directions gives an upper bound
    on it, so cheap passes over a few put most candidates at or below threshold: with three
    fingers, each column's PREFILTER_DIRECTIONS of least rest support (the rests' ±u0 among
    them) in NumPy for every candidate; then, where enough candidates and directions are left,
    BOUND_FIRST_PASS deciding directions (`_deciding_directions`) in `_first_pass`, in float32
    with BoundTables' margin (three fingers have about 200 directions: that pass cuts the
    blocks of exact bounds the search makes from 7.1 to 2.8 an iteration on the knight). The
    exact bounds of the rest are computed only as the search reaches them (`in_bound_order`):
    "first" usually stops within a few of thousands. (With four fingers the prefilter kept 95%
    of the knight's candidates, and cost W6 5%.)

    Args:
      tables: BoundTables of the (N, m, 6) wrenches; own: (n, m, 6) the grasp's wrenches;
      candidates: (C,) point indices, candidate_wrenches (C, m, 6) theirs (or a _Gathered);
      facet_contacts: (J,) positions in the grasp that may be replaced; directions: (U, 6)
      unit; threshold: the quality a candidate must beat; rest: _rest_support(own,
      directions, facet_contacts), when the caller holds it.
    Returns:
      (rows, ceilings, exact, tighter): rows (P,) indices into candidates; ceilings (P, J)
      upper bounds on their exact bounds (inf where nothing was computed); exact(rows) ->
      (len(rows), J) the exact bounds; tighter(rows) -> (len(rows), J) closer ceilings, at
      about a third of the cost (None for a table without the polygon form, and for three
      fingers). Every candidate not in rows has every exact bound at or below threshold: it
      can never win.
    """
    if rest is None:
        rest = _rest_support(own, directions, facet_contacts)

    if len(own) == 3:  # the rests are two contacts, with support 0 along their ±u0
        # each replaceable contact's own nearest directions, so that every column is constrained
        few = np.unique(np.argsort(rest, axis=1, kind="stable")[:, :PREFILTER_DIRECTIONS])
        support = _supports(candidate_wrenches[:], directions[few])  # (C, K): all gathered
        bounds = np.min(np.maximum(rest[None, :, few], support[:, None, :]), axis=-1)
        rows = np.flatnonzero(_short_max(bounds) > threshold)
    else:  # no ceilings yet (None: inf): every candidate
        bounds, rows = None, np.arange(len(candidates))
    lowest_rest = np.min(rest, axis=0)  # (U,)
    order = np.argsort(lowest_rest, kind="stable")
    ascending = lowest_rest[order]
    if len(rows) > 2 * BOUND_BLOCK and len(directions) > 2 * BOUND_FIRST_PASS:
        deciding = _deciding_directions(
            tables, candidates, rows, directions, rest, BOUND_FIRST_PASS, order
        )
        fast = _first_pass(tables, candidates[rows], directions[deciding], rest[:, deciding])
        fast += tables.margin
        if bounds is None:  # rows is every candidate (no (C, J) copy: 2.3 % of a W6 iteration)
            bounds = fast
        else:
            bounds[rows] = fast
        rows = rows[_short_max(fast) > threshold]
    if bounds is None:
        bounds = np.full((len(candidates), len(facet_contacts)), np.inf)

    def near(block):
        # A direction where every column's rest support exceeds every ceiling of the block
        # (an exact bound is at most its ceiling, to BOUND_SLACK) is never where a bound of
        # the block is reached, so the minimum over the others is the same number. Left: 57-59 %
        # of four fingers' directions on the knight and the drill, 16 % of three fingers'. In
        # ascending order of their least rest support, so that the loop stops a block of
        # candidates early where none of its bounds can still be lowered.
        top = np.max(bounds[block])
        kept = order[: np.searchsorted(ascending, top + BOUND_SLACK, side="right")]
        return order if not np.isfinite(top) or len(kept) == 0 else kept

    def exact(block):
        at = near(block)
        return _exact_bounds(tables.exact, candidates[block], directions[at], rest[:, at])

    def tighter(block):
        # The first pass again, over the directions exact() would take: float32 on the
        # polygon form, so about a third of an exact block's cost, and the new ceilings are
        # within the margin of the exact bounds. They are kept, so that exact() then takes
        # fewer directions.
        at = near(block)
        fast = _first_pass(tables, candidates[block], directions[at], rest[:, at])
        bounds[block] = np.minimum(bounds[block], fast + tables.margin)
        return bounds[block]

    # Three fingers: the search made as many rows exact with closer ceilings as without (W5
    # "best": 886 of 934 an iteration), so their cost was all extra (0.935x).
    useful = tables.polygons is not None and len(own) > 3
    return rows, bounds[rows], exact, (tighter if useful else None)


def in_bound_order(rows, ceilings, exact, n_cols, floor, tighter=None):
    """The (flat index, bound) pairs of `rows`, flat = row * n_cols + j, in descending order of
    their exact bounds above `floor` (ties in index order, as np.argsort(-bounds,
    kind="stable")), computing those only when their ceilings could reach the top: a function
    take(size) -> (flats (K,) int64, bounds (K,)), the next K = size pairs (fewer only at the
    end).

    Args:
      rows: (P,) row indices; ceilings: (P, J) upper bounds on their exact bounds, to
        BOUND_SLACK (exact() may compute them otherwise than the ceilings were, so they may
        differ in the last bit); exact(rows) -> (len(rows), J); floor: bounds at or below it
        are never given; tighter(rows) -> (len(rows), J): closer ceilings, cheaper than
        exact(), or None.

    Rows are made exact BOUND_BLOCK at a time in order of their highest ceiling, until `size`
    of the exact bounds not yet given are above the next row's ceiling plus BOUND_SLACK (or no
    row is left above the floor): a row below that ceiling holds nothing that comes before
    them. The bounds made and not yet given are kept sorted, each block merged in by one
    lexsort, so a batch costs a few NumPy calls (a heap of each block's head, a pair at a time,
    took 0.6 ms of a 7 ms W6 iteration).

    With tighter(), a block of rows gets closer ceilings first and joins a second pool, sorted
    by them; the next row is then the higher of the two pools' heads, and the rows of the
    second above the first's head are made exact. On the YCB drill with four fingers "first"
    had made 483 rows exact an iteration, of which 125 held a bound the search reached.
    """
    highest = _short_max(ceilings)
    order = np.argsort(-highest, kind="stable")
    pool, highest = rows[order] * n_cols, highest[order] + BOUND_SLACK
    columns = np.arange(n_cols)
    state = {"made": 0, "bounds": np.zeros(0), "flats": np.zeros(0, np.int64)}
    # the second pool: rows (as flat index of column 0) and their closer ceilings, descending
    state.update(closer=np.zeros(0, np.int64), closer_highest=np.zeros(0))

    def take(size):
        while True:
            made, bounds = state["made"], state["bounds"]
            coarse = highest[made] if made < len(pool) else -np.inf
            closer, closer_highest = state["closer"], state["closer_highest"]
            fine = closer_highest[0] if len(closer) else -np.inf
            frontier = max(coarse, fine)
            if frontier <= floor:
                frontier = -np.inf  # no row left that could pass the floor
            ready = len(bounds) - np.searchsorted(bounds[::-1], frontier, side="right")
            if ready >= size or frontier == -np.inf:
                break
            if tighter is not None and coarse >= fine:
                block = pool[made : made + BOUND_BLOCK]
                state["made"] = made + len(block)
                top = _short_max(tighter(block // n_cols)) + BOUND_SLACK
                keep = top > floor
                closer = np.concatenate([closer, block[keep]])
                closer_highest = np.concatenate([closer_highest, top[keep]])
                by = np.argsort(-closer_highest, kind="stable")
                state["closer"], state["closer_highest"] = closer[by], closer_highest[by]
                continue
            if tighter is None:
                block = pool[made : made + BOUND_BLOCK]
                state["made"] = made + len(block)
            else:  # the second pool's rows above the first's head (at least its own head)
                count = max(1, min(BOUND_BLOCK, int(np.sum(closer_highest > coarse))))
                block = closer[:count]
                state["closer"], state["closer_highest"] = closer[count:], closer_highest[count:]
            new = exact(block // n_cols).ravel()
            keep = new > floor
            flats = np.concatenate([state["flats"], (block[:, None] + columns).ravel()[keep]])
            bounds = np.concatenate([bounds, new[keep]])
            by = np.lexsort((flats, -bounds))
            state["bounds"], state["flats"] = bounds[by], flats[by]
        k = min(size, ready)
        flats, bounds = state["flats"], state["bounds"]
        state["flats"], state["bounds"] = flats[k:], bounds[k:]
        return flats[:k], bounds[:k]

    return take


class _Cuts:
    """Bounds from the facets of candidates already tried (cutting planes).

    A candidate that loses has a facet at distance <= best_q from the origin; its normal u is a
    direction along which other candidates are likely short too, and max(rest_j(u), h_c(u)) is
    an upper bound on each of their qualities like any other direction's. Skipping a candidate
    whose bound falls below best_q changes no result: it could not have improved. The bound is
    evaluated only for the candidates the loop reaches, a block of them at a time (one compiled
    call per block, support_loops.cut_bounds, and one more per block for the directions added
    while it is tried).
    """

    def __init__(self, own, facet_contacts):
        self.own = own  # (n, m, 6)
        self.facet_contacts = facet_contacts
        self.directions = np.zeros((0, 6))
        self.rest = np.zeros((len(facet_contacts), 0))  # (J, K)

    def add(self, equations, best_q):
        near = equations[-equations[:, -1] <= best_q]  # facets that cut the ball
        if len(near) == 0:
            return
        # The nearest few: any subset of directions bounds, and the nearest cut deepest.
        self.add_direction(near[np.argsort(-near[:, -1], kind="stable")[:CUTS_PER_HULL], :6])

    def add_direction(self, directions):
        """Adds (K, 6) or (6,) unit directions."""
        directions = np.reshape(directions, (-1, 6))
        self.directions = np.concatenate([self.directions, directions])
        self.rest = np.concatenate(
            [self.rest, _rest_support(self.own, directions, self.facet_contacts)], axis=1
        )

    def bounds(self, wrenches, cols, start=0):
        """(B,) cut bounds on replacing contacts facet_contacts[cols] (B,) by points' (B, m, 6)
        wrenches, over the directions from `start` on (inf where there are none)."""
        return support_loops.cut_bounds(wrenches, cols, self.directions, self.rest, start)


def _uncut(take, n_cols, cuts, candidate_wrenches, limit, reaches):
    """Yields the (flat index, bound) pairs that take(size) gives (in_bound_order's batches)
    and the cuts do not rule out, until a bound cannot reach (reaches(bound) is False: the
    bounds come in descending order, so no later one can).

    A pair is ruled out when its cut bound over every direction `cuts` holds when the search
    comes to it is at or below limit(); both only grow as the search goes on, so a pair ruled
    out stays so. The cut bounds are computed for a batch of pairs at a time (8 first, as the
    search often stops there, doubling to CUT_BLOCK), brought up to date with the directions
    added since for the pairs not yet passed, and the pairs ruled out passed over in one step
    (on three fingers most pairs the search reaches are).
    """
    size = 8
    while True:
        flats, bounds = take(size)
        if len(flats) == 0:
            return
        size = min(2 * size, CUT_BLOCK)
        c, cols = np.divmod(flats, n_cols)
        wrenches = candidate_wrenches[c]
        values, seen, i = cuts.bounds(wrenches, cols), len(cuts.directions), 0
        while i < len(flats):
            if len(cuts.directions) > seen:  # directions added since: the rest catch up
                values[i:] = np.minimum(values[i:], cuts.bounds(wrenches[i:], cols[i:], seen))
                seen = len(cuts.directions)
            live = np.flatnonzero(values[i:] > limit())
            if len(live) == 0:
                break
            i += int(live[0])
            if not reaches(bounds[i]):
                return
            yield int(flats[i]), float(bounds[i])
            i += 1
        if not reaches(bounds[-1]):
            return


def _walk_start(mine, col, directions, rest, cuts):
    """The direction held, the bound's and then the cuts', on which a trial's support
    max(rest_j(u), h_c(u)) is least (the first where several are), for the candidate's (m, 6)
    wrenches `mine` replacing contact facet_contacts[col]: where the polar walk starts."""
    least, at = support_loops.least_support(mine, directions, rest[col])
    cut_least, cut_at = support_loops.least_support(mine, cuts.directions, cuts.rest[col])
    return cuts.directions[cut_at] if cut_least < least else directions[at]


def _more_starts(mine, col, directions, rest, cuts):
    """The polar walk's further starts after _walk_start's fails: up to WALK_STARTS - 1
    directions held, of least trial support each in a region of the sphere more than 60
    degrees from the starts before it (support_loops.spread_starts)."""
    every = np.concatenate([directions, cuts.directions])
    supports = np.concatenate([rest[col], cuts.rest[col]])
    starts = support_loops.spread_starts(mine, every, supports, WALK_STARTS, 0.5)
    return every[starts[1:]]


class _Gathered:
    """table[candidates], gathered only where it is indexed: with four fingers most
    candidates' wrenches are never read, and the whole (C, m, 6) took 0.4 ms of an 18 ms
    iteration on the YCB drill (8,000 candidates)."""

    def __init__(self, table, candidates):
        self.table, self.candidates = table, candidates

    def __getitem__(self, index):
        return self.table[self.candidates[index]]


def hull_optimize(table, grasp, first, max_iter, tables=None):
    """One restart of Algorithm 2 with exact hulls.

    Args:
      table: (N, m, 6) primitive wrenches of every point.
      grasp: (n,) initial contacts.
      first: accept the first improving candidate (in bound order); otherwise the best, ties
        (within 2 TIE_RTOL) to the lowest point index, then slot.
      max_iter: most swaps.
      tables: bound_tables(table), when the caller holds them.
    Returns:
      (grasp (n,), history (k+1,) of qualities).
    """
    edges = table.shape[1]
    tables = bound_tables(table) if tables is None else tables
    grasp = np.array(grasp)
    current = quality_hull(table[grasp].reshape(-1, 6))
    quality = ball_radius(current)
    history, rest_hulls = [quality], {}
    carried = np.zeros((0, 6))  # the latest cut directions, kept across iterations
    while quality > 0 and len(history) <= max_iter:
        plane, facet_contacts = closest_facet(current, edges)
        beyond = _beyond(tables, plane)  # Ω_C
        beyond[grasp] = False
        candidates = np.flatnonzero(beyond)
        if len(candidates) == 0:
            break
        directions = _directions(table, grasp, facet_contacts, current, rest_hulls)
        own, candidate_wrenches = table[grasp], _Gathered(table, candidates)
        threshold = quality * (1 + IMPROVE_RTOL)
        rest = _rest_support(own, directions, facet_contacts)
        rows, ceilings, exact, tighter = candidate_bounds(
            tables, own, candidates, candidate_wrenches, facet_contacts, directions, threshold, rest
        )
        best_q, tied = threshold, []  # tied: (point, slot, q, grasp, hull) near best_q
        cuts = _Cuts(own, facet_contacts)
        # The last iterations' cut directions start this one's cuts: the grasp differs by a
        # contact, and its candidates are often short along them too, so fewer need a walk or
        # a hull (walks and hulls an iteration: the YCB drill 11.5 and 2.5 -> 7.8 and 2.1,
        # three fingers on the knight 17.2 and 1.6 -> 13.7 and 1.5; CPU time -3 to -10 %).
        # Like every cut, they only skip candidates that cannot improve.
        if len(carried):
            cuts.add_direction(carried)
        # The swaps the cuts rule out are passed over as the search reaches them (_uncut), not
        # taken out of each block before it is made exact: that emptied 1 of 424 blocks on the
        # YCB drill, 9 of 407 with three fingers on the knight, and cost more than it saved
        # (without it, 1-3 % less CPU time with four fingers, the same with three).
        take = in_bound_order(rows, ceilings, exact, len(facet_contacts), threshold, tighter)

        def reaches(bound):  # whether a bound can still win, or tie; every bound is above
            # threshold, so a candidate that cannot improve never ties
            return bound >= best_q * (1 - 2 * TIE_RTOL) if tied else bound > best_q

        for flat, _ in _uncut(
            take,
            len(facet_contacts),
            cuts,
            candidate_wrenches,
            lambda: best_q * (1 - CUT_RTOL),  # a facet of an earlier candidate rules it out
            reaches,
        ):
            c, col = divmod(int(flat), len(facet_contacts))
            trial = grasp.copy()
            trial[facet_contacts[col]] = candidates[c]
            wrenches = table[trial].reshape(-1, 6)
            # Most candidates tried lose: a direction of support under best_q proves it without
            # a hull, and cuts the candidates after it like a losing hull's facets.
            target = best_q * (1 - CUT_RTOL)
            start = _walk_start(candidate_wrenches[c], col, directions, rest, cuts)
            short = short_direction(wrenches, start, target)
            if short is None:  # other starts, before a hull
                for start in _more_starts(candidate_wrenches[c], col, directions, rest, cuts):
                    short = short_direction(wrenches, start, target)
                    if short is not None:
                        break
            if short is not None:
                cuts.add_direction(short)
                continue
            trial_hull = quality_hull(wrenches)
            q = ball_radius(trial_hull)
            if q > best_q or (tied and q >= best_q * (1 - 2 * TIE_RTOL)):
                best_q = max(best_q, q)
                band = best_q * (1 - 2 * TIE_RTOL)
                tied = [t for t in tied if t[2] >= band]
                tied.append((int(candidates[c]), int(facet_contacts[col]), q, trial, trial_hull))
                if first:
                    break
            if trial_hull is not None:
                cuts.add(trial_hull.equations, best_q)
        carried = cuts.directions[max(0, len(cuts.directions) - CARRIED_CUTS) :]
        if not tied:
            break
        # "best": the lowest point (then slot) among the swaps within TIE_RTOL of the best, the
        # rule of the seven-finger kernel, so that the order candidates are tried in (bounds,
        # rounding) never decides between equally good swaps, such as a symmetric object's
        # mirror images. "first": the one improving swap found.
        _, _, quality, grasp, current = min(tied, key=lambda t: t[:2])
        history.append(quality)
    return grasp, np.array(history)
