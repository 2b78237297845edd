"""Algorithm 1: force-closure grasps without a force-closure test per iteration.

Each restart draws n-1 random contacts S. A wrench w completes an FC grasp with S exactly when it
lies in the open cone C2 = -int cone(S). If C2 holds no point of Ω, every point of C1 = cone(S)
is labelled explored, a random point of Ω - C1 - C2 that is not explored replaces the contact of
S nearest to it in wrench space, and the search goes on.

Seven frictionless contacts: S is a 6x6 basis, cone coordinates λ = S^-T w come from one inverse,
and the whole loop runs in JAX (lax.while_loop; restarts in chunks through lax.map).
Otherwise cone(S) has facets that Qhull finds (hull of S ∪ {O}), or with four fingers an
enumeration of the faces they meet (`polygon_facets`); a compiled loop screens every point
against a few of them (`cone_screen`; a jitted kernel for three fingers, whose cone is flat),
and the points left are classified against all: by the same loop in float32 where rounding
cannot decide (four or more fingers), by a jitted float64 kernel otherwise.
"""

from __future__ import annotations

import functools
import hashlib
import os
import typing
import weakref

import jax
import jax.numpy as jnp
import numpy as np

# (SciPy: imported in the functions that use it, as importing it takes 0.3-0.5 s of a command.)
from jaxgrasp._src import batching, compilation, progress
from jaxgrasp._src.checks import check_choice, check_count
from jaxgrasp._src.contact import (
    ContactModel,
    object_wrenches,
    point_wrenches,
    primitive_wrenches,
    wrench_blocks,
)
from jaxgrasp._src.errors import InputError
from jaxgrasp._src.hull import cone_facets, rank
from jaxgrasp._src.objects import GraspObject
from jaxgrasp._src.sizes import (
    CLASSIFY_BLOCK,
    CLASSIFY_CALL,
    CONE_FACETS_PADDED,
    CONE_SCREEN_FACETS,
    FLAT_SCREEN_FACETS,
    MASK_BUDGET,
    RESTART_CHUNK,
    SUPPORT_DIRECTIONS,
    bucket,
    pad_points,
)
from jaxgrasp._src.stored import cached_arrays
from jaxgrasp._src.tolerances import CLASSIFY_TOL, CONE_SCREEN_SLACK, RANK_RTOL

# Status codes, one per restart (inside jit a restart reports, it does not raise).
FOUND, EXHAUSTED, MAX_ITER, NO_FC_POSSIBLE = 0, 1, 2, 3
STATUS_NAMES = {
    FOUND: "found",
    EXHAUSTED: "exhausted",
    MAX_ITER: "max_iter",
    NO_FC_POSSIBLE: "no_fc_possible",
}
_RUNNING = -1
MODES = ("any", "all")


class FCResult(typing.NamedTuple):
    """Algorithm 1 over R restarts of n fingers.

    Attributes:
      found: (R,) bool, an FC grasp was found.
      grasps: (R, n) int, the base S plus one completion (seeded choice); -1 where not found.
      bases: (R, n-1) int, the final S of each restart.
      completions: list of R int arrays, every point of C2: each completes an FC grasp with S.
      iterations: (R,) int, replacements made in S (0: the first S had a completion).
      status: (R,) str, "found", "exhausted" (every point explored), "max_iter" or
        "no_fc_possible" (the origin is not strictly inside the hull of all of Ω's wrenches).
    """

    found: np.ndarray
    grasps: np.ndarray
    bases: np.ndarray
    completions: list
    iterations: np.ndarray
    status: np.ndarray


@jax.jit
def _fold(seed, indices):
    base = jax.random.PRNGKey(seed)
    return jax.vmap(lambda i: jax.random.fold_in(base, i))(indices)


def restart_keys(seed, first, count):
    """(count, 2) keys of restarts first .. first+count-1: each depends on (seed, index) only."""
    return compilation.run(_fold, jnp.asarray(seed, jnp.uint32), jnp.arange(first, first + count))


def _split(key):
    """A restart's streams: initial set, replacements. (The third is unused: the completion is
    picked on the host by a NumPy generator seeded with the restart's key; the split stays
    three-way so that the first two streams, hence every seeded result, stay as they are.)"""
    return jax.random.split(key, 3)


def _initial_set(key, n_points, size):
    """size distinct indices, uniform over all ordered choices.

    Draw i is uniform over the n_points - i unused indices: a uniform r in [0, n_points - i)
    steps past each earlier pick at or below it, in increasing order. jax.random.choice without
    replacement shuffles all n_points instead, which costs more than a whole restart."""
    draws = jax.random.randint(
        _split(key)[0], (size,), 0, n_points - jnp.arange(size), dtype=jnp.int64
    )
    picks = draws[:1]
    for i in range(1, size):
        r, earlier = draws[i], jnp.sort(picks)
        for p in range(i):
            r = r + (r >= earlier[p])
        picks = jnp.append(picks, r)
    return picks


def _random_member(key, mask):
    """A uniformly random index where mask is True (index 0 when none is)."""
    return jnp.argmax(jnp.where(mask, jax.random.uniform(key, mask.shape), -1.0))


def _nearest(rows, row):
    """The index of the row of rows (k, 6) nearest to row (6,)."""
    return jnp.argmin(jnp.linalg.norm(rows - row, axis=1))


def _replace_nearest(base, normal_wrenches, key, candidates):
    """Swaps the contact of S nearest (in wrench space) to a random candidate for it."""
    new = _random_member(key, candidates)
    return base.at[_nearest(normal_wrenches[base], normal_wrenches[new])].set(new)


class _SimplexState(typing.NamedTuple):
    base: jax.Array  # (6,) int
    explored: jax.Array  # (N,) bool
    c2: jax.Array  # (N,) bool
    iteration: jax.Array  # () int
    status: jax.Array  # () int


def _simplex_search(wrenches, n_points, key, max_iter, active=True):
    """One restart, seven frictionless fingers. wrenches: (N', 6), the n_points wrenches padded
    with zero rows (sizes.POINT_ALIGN: XLA's loops are slower over odd counts); the padding is
    in C1, so never a candidate or a completion, and the random draws see n_points only, so it
    changes no result. max_iter may be traced; an inactive restart (padding) does nothing."""
    n_padded = wrenches.shape[0]
    step_key = _split(key)[1]

    wrenches_t = wrenches.T  # points on the minor axis

    def classify(base):
        s = wrenches[base]  # rows are the six wrenches
        inv = jnp.linalg.inv(s)
        ok = jnp.max(jnp.abs(s @ inv - jnp.eye(6))) < 1e-8  # S spans R^6
        # Cone coordinates lam = w @ inv, one (N',) row per k, unrolled so that XLA makes one
        # loop over the points (a (N', 6) product and reductions over its rows are slower).
        lam = [sum(wrenches_t[i] * inv[i, k] for i in range(6)) for k in range(6)]
        in_s = jnp.zeros(n_padded, bool).at[base].set(True)
        c1 = ok & functools.reduce(jnp.logical_and, [x > -CLASSIFY_TOL for x in lam])
        c2 = ok & functools.reduce(jnp.logical_and, [x < -CLASSIFY_TOL for x in lam]) & ~in_s
        return c1 | in_s, c2

    def body(state):
        c1, c2 = classify(state.base)
        explored = state.explored | c1
        candidates = ~explored
        found = jnp.any(c2)
        status = jnp.where(
            found,
            FOUND,
            jnp.where(
                ~jnp.any(candidates),
                EXHAUSTED,
                jnp.where(state.iteration >= max_iter, MAX_ITER, _RUNNING),
            ),
        )
        # A cond, not a where: the random pick costs a uniform draw per point, and most
        # restarts end at their first classification.
        base = jax.lax.cond(
            status == _RUNNING,
            lambda: _replace_nearest(
                state.base,
                wrenches,
                jax.random.fold_in(step_key, state.iteration),
                candidates[:n_points],
            ),
            lambda: state.base,
        )
        iteration = state.iteration + (status == _RUNNING).astype(state.iteration.dtype)
        return _SimplexState(base, explored, c2, iteration, status.astype(state.status.dtype))

    init = _SimplexState(
        _initial_set(key, n_points, 6),
        jnp.zeros(n_padded, bool),
        jnp.zeros(n_padded, bool),
        jnp.zeros((), jnp.int64),
        jnp.where(active, _RUNNING, MAX_ITER).astype(jnp.int64),
    )
    final = jax.lax.while_loop(lambda s: s.status == _RUNNING, body, init)
    return final.base, final.iteration, final.status, final.c2[:n_points]


@functools.partial(jax.jit, static_argnums=(0, 1))
def _simplex_chunk(max_iter, n_points, wrenches, keys, active):
    """Restarts one after another (lax.map): each stops as soon as it is done. Inactive rows
    (padding) stop at once."""

    def one(x):
        key, on = x
        return _simplex_search(wrenches, n_points, key, max_iter, on)

    return jax.lax.map(one, (keys, active))


@compilation.traced_tree
class _Surface(typing.NamedTuple):
    """The object's points and inward normals on the device, with its torque centre and scale.
    The classification kernels build each block's wrenches from them, so that the (N, m, 6)
    table is never held: it is 127 MB at 330k points and 8 cone edges, the points and normals 16
    MB. (XLA fuses those products, so its wrenches may differ from object_wrenches' in the last
    bit.) Not padded: the kernels gather the rows they are given, whole CLASSIFY_BLOCKs of them
    (_every_point); a padded copy made on the host had left its 16 MB resident beside it."""

    points: jax.Array
    normals: jax.Array
    center: jax.Array
    torque_scale: jax.Array


def _surface(obj):
    return _Surface(
        jnp.asarray(obj.points),
        jnp.asarray(obj.normals),
        jnp.asarray(obj.center),
        jnp.asarray(obj.torque_scale, jnp.float64),
    )


def _every_point(n_points):
    """Every point's row, padded with point 0 to whole CLASSIFY_BLOCKs (the kernels' rows)."""
    rows = np.zeros(n_points + (-n_points % CLASSIFY_BLOCK), np.int64)
    rows[:n_points] = np.arange(n_points)
    return rows


def _by_point_blocks(classify, model, surface, rows):
    """Runs classify(block (B, m, 6)) -> a tuple of (B,) masks over the points `rows` (R,), R a
    multiple of CLASSIFY_BLOCK, in blocks (lax.map), each block's wrenches built from its points
    and normals, so that neither the wrench table nor the (N, m, F) products against hundreds of
    facets ever exist at once. Returns (R,) masks."""

    def one(block):
        points, normals = block
        wrenches = primitive_wrenches(points, normals, surface.center, surface.torque_scale, model)
        return classify(wrenches)

    blocks = tuple(
        x[rows].reshape(-1, CLASSIFY_BLOCK, 3) for x in (surface.points, surface.normals)
    )
    return tuple(x.reshape(-1) for x in jax.lax.map(one, blocks))


@functools.partial(jax.jit, static_argnums=0)
def _classify_cone(model, surface, normals, rows, slack):
    """The points `rows` against cone(S) given its facet normals (F, 6), padded by repetition.

    Returns (c1, c2_any, c2_all), each (R,) bool: all wrenches in cone(S); any / all wrenches
    strictly in C2. slack (0.0: exact) loosens each test, so that over a subset of the facets
    they become necessary conditions of the exact ones over all (the screen).
    """

    def classify(w):
        d = jnp.einsum("nmk,fk->nmf", w, normals)
        in_c2 = jnp.min(d, axis=-1) > CLASSIFY_TOL - slack
        in_c1 = jnp.max(d, axis=-1) < CLASSIFY_TOL + slack
        return jnp.all(in_c1, axis=1), jnp.any(in_c2, axis=1), jnp.all(in_c2, axis=1)

    return _by_point_blocks(classify, model, surface, rows)


@functools.partial(jax.jit, static_argnums=0)
def _classify_flat_cone(model, surface, normals, u, rows):
    """The points `rows` against a cone(S) that spans only the hyperplane H0 = u^⊥ (two
    frictional fingers).

    A contact's wrenches w_i, w_j on opposite sides of H0 combine into z = (-u·w_j) w_i +
    (u·w_i) w_j in H0. The cone of S and the contact is the cone of S, the z and the wrenches
    off H0, so the contact completes an FC grasp when it has wrenches on both sides and a z lies
    in C2 of H0 (mode "any"; "all": every such z does).

    Each unordered pair i < j is formed once: z_ji = -z_ij exactly (rounding is symmetric), so
    z_ji's test min_f z_ji·n_f > tol is max_f z_ij·n_f < -tol, and the m(m-1)/2 pairs give the
    masks of all m^2 ordered ones bit for bit, in two thirds of the time.

    Args:
      model: the ContactModel; surface: _Surface; normals: (F, 6) facets of cone(S) inside H0;
        u: (6,); rows: (R,) points.
    Returns:
      (c1, c2_any, c2_all) as _classify_cone; c1 is empty (S itself: the caller's).
    """
    first, second = np.triu_indices(model.cone_edges, 1)

    def classify(w):
        side = w @ u  # (B, m)
        si, sj = side[:, first], side[:, second]
        z = -sj[:, :, None] * w[:, first] + si[:, :, None] * w[:, second]  # (B, P, 6)
        d = jnp.einsum("npk,fk->npf", z, normals)
        limit = CLASSIFY_TOL * jnp.maximum(jnp.linalg.norm(z, axis=-1), 1e-300)
        up = (si > CLASSIFY_TOL) & (sj < -CLASSIFY_TOL)  # w_i above H0, w_j below: z_ij
        down = (sj > CLASSIFY_TOL) & (si < -CLASSIFY_TOL)  # the other way round: z_ji
        in_c2 = jnp.where(up, jnp.min(d, axis=-1) > limit, jnp.max(d, axis=-1) < -limit)
        pair = up | down
        any_c2 = jnp.any(pair & in_c2, axis=1)
        all_c2 = any_c2 & jnp.all(~pair | in_c2, axis=1)
        return jnp.zeros_like(any_c2), any_c2, all_c2

    return _by_point_blocks(classify, model, surface, rows)


@functools.partial(jax.jit, static_argnums=0)
def _flat_screen(model, surface, normals, u, rows, slack):
    """A necessary condition of _classify_flat_cone's c2_any (and so of c2_all), (R,) bool,
    each test loosened by slack: the point has a wrench above H0 and one below, and for each of
    the (K, 6) normals (a subset of cone(S)'s facets) a wrench on its positive side, since every
    z is a positive combination of the point's wrenches, and n·z > 0 needs some n·w_k > 0.

    On the knight (3 fingers, mu 0.5, 40 bases) 45 % of the points straddle H0, 11 % also pass
    16 facets spread over Qhull's list, and 3 % complete S.
    """

    def classify(w):
        side = w @ u  # (B, m)
        above = jnp.any(side > CLASSIFY_TOL - slack, axis=1)
        straddles = above & jnp.any(side < slack - CLASSIFY_TOL, axis=1)
        reach = jnp.max(jnp.einsum("nmk,fk->nmf", w, normals), axis=1) > -slack  # (B, K)
        return (straddles & jnp.all(reach, axis=1),)

    return _by_point_blocks(classify, model, surface, rows)


# _replace_nearest in two calls, for the host loop of the general case: the mean wrenches it
# compares are computed there for S and the new point only, not held for all N points.
# (the replacement's key folded in inside the kernel, as the seven-finger loop does: eagerly it
# was a kernel of its own that each helper process compiled)
_replacement_jit = jax.jit(
    lambda step_key, iteration, mask: _random_member(jax.random.fold_in(step_key, iteration), mask)
)
_nearest_jit = jax.jit(_nearest)


@functools.partial(jax.jit, static_argnums=(0, 1))
def _starts_jit(n_points, size, keys):
    """Every restart's first S and replacement key, (R, size) and (R, 2), in one kernel."""
    return (
        jax.vmap(lambda key: _initial_set(key, n_points, size))(keys),
        jax.vmap(lambda key: _split(key)[1])(keys),
    )


def _cone_facets(wrenches):
    """hull.cone_facets of the (k, m, 6) wrenches of S; for three frictional contacts
    (four fingers) by polygon_facets' enumeration of the faces a facet meets, without Qhull:
    0.32 against 2.76 ms on the YCB drill (the same facets to 2.2e-10 on 300 random sets),
    where Qhull had been a quarter of a restart. Qhull where the enumeration does not apply (a
    flat cone, wrenches not of polygon form)."""
    if len(wrenches) == 3 and wrenches.shape[1] >= 3:
        from jaxgrasp._src import polygon_facets  # (numba: imported where it is used)

        normals = polygon_facets.three_contact_cone_facets(wrenches)
        if normals is not None:
            return np.ascontiguousarray(normals), None
    return cone_facets(wrenches.reshape(-1, 6))


def classify_against_cone(obj, model, base, mode, held=None):
    """Algorithm 1's classification of every point against cone(S), S = the base's wrenches.

    Args:
      obj: a GraspObject; model: a frictional ContactModel; base: (k,) contacts of S;
      mode: "any" or "all"; held: _held(obj, model), when the caller holds it.
    Returns:
      (c1, c2), (N,) bool: contacts wholly in cone(S) (S itself included), and the contacts
      that complete S to an FC grasp.
    """
    n_points = obj.n_points
    facets = _cone_facets(point_wrenches(obj, model, base))
    in_s = np.zeros(n_points, bool)
    in_s[base] = True
    if facets is None:  # S spans too little: C1 and C2 are empty
        return in_s, np.zeros(n_points, bool)
    normals, u = facets
    if len(normals) == 0 and u is None:  # S alone is FC: every point completes it
        return in_s, ~in_s
    if len(normals) == 0:  # cone(S) is all of H0: a contact completes S
        both = np.zeros(n_points, bool)  # when it has wrenches strictly on both sides
        for start, w in wrench_blocks(obj, model):
            side = w @ u
            both[start : start + len(w)] = np.any(side > CLASSIFY_TOL, axis=1) & np.any(
                side < -CLASSIFY_TOL, axis=1
            )
        return in_s, both & ~in_s
    surface, form = _held(obj, model) if held is None else held
    if form is not None:
        from jaxgrasp._src import cone_screen  # (numba: imported where it is used)
    # The compiled screen always runs (over every facet of a cone with no more than
    # CONE_SCREEN_FACETS), so that the exact test meets one or two shapes, CLASSIFY_CALL points
    # and at least CONE_FACETS_PADDED facets: a cone of few facets tested on every point would
    # be a shape of its own, which each helper process compiles when it first meets one.
    screens = u is None and (form is not None or len(normals) > CONE_SCREEN_FACETS)
    size = bucket(len(normals))
    if screens:
        size = max(size, CONE_FACETS_PADDED)
    padded = jnp.asarray(np.resize(normals, (size, 6)))
    if u is None:

        def exact(rows):
            return compilation.run(_classify_cone, surface, padded, rows, 0.0, static=(model,))

        screen = None
        if screens:  # CONE_SCREEN_FACETS spread over Qhull's list
            spread = np.linspace(0, len(normals) - 1, CONE_SCREEN_FACETS).astype(np.int64)
            if form is not None:  # the compiled screen on the polygon form (cone_screen)
                few = normals if len(normals) <= CONE_SCREEN_FACETS else normals[spread]
                screen = (cone_screen.screen(form, few),)
            else:
                screen = compilation.run(
                    _classify_cone,
                    surface,
                    normals[spread],
                    _every_point(n_points),
                    CONE_SCREEN_SLACK,
                    static=(model,),
                )[:2]
    else:
        u = jnp.asarray(u)

        def exact(rows):
            return compilation.run(_classify_flat_cone, surface, padded, u, rows, static=(model,))

        spread = np.linspace(0, len(normals) - 1, FLAT_SCREEN_FACETS).astype(np.int64)
        screen = compilation.run(
            _flat_screen,
            surface,
            normals[spread],
            u,
            _every_point(n_points),
            CONE_SCREEN_SLACK,
            static=(model,),
        )
    masks = np.zeros((3, n_points), bool)
    if screen is None:
        masks[:] = np.asarray(exact(_every_point(n_points)))[:, :n_points]
    else:
        # The screen, a necessary condition of each mask, leaves the points that may be in C1
        # or C2 (1-20% with four fingers on the knight and the YCB drill, about 11% with
        # three); the exact test meets only those (with the polygon form, only those that
        # `classes` leaves), CLASSIFY_CALL at a time, or one CLASSIFY_BLOCK when they fit (two
        # compiled shapes). A point's masks do not depend on the points beside it.
        rows = np.flatnonzero(np.any([np.asarray(x)[:n_points] for x in screen], axis=0))
        if form is not None and u is None:
            # the compiled loop decides the points left against every facet, in float32, where
            # its rounding cannot change a mask; the exact test gets the others, a few points
            # near S's own (whose masks are set below) or on a facet's plane
            c1, c2_any, c2_all, sure = cone_screen.classes(form, normals, rows)
            masks[:, rows] = c1, c2_any, c2_all
            rows = rows[~sure & ~in_s[rows]]
        for start in range(0, len(rows), CLASSIFY_CALL):
            part = rows[start : start + CLASSIFY_CALL]
            call = CLASSIFY_BLOCK if len(part) <= CLASSIFY_BLOCK else CLASSIFY_CALL
            masks[:, part] = np.asarray(exact(np.resize(part, call)))[:, : len(part)]
    c1, c2_any, c2_all = masks
    c1[base], c2_any[base], c2_all[base] = True, False, False
    return c1, c2_any if mode == "any" else c2_all


def _restart_starts(keys, n_points, size):
    """What each restart draws from its (R, 2) key before its loop: a list of R (its first S,
    size contacts of n_points; the key of its replacements). One kernel for them all, R padded
    to a power of two (a few compiled shapes): an eager split and a kernel call a restart had
    taken 18-24 ms for 100, and 142-753 ms in a new process (against 0.2-0.3 and 47-55)."""
    keys = np.asarray(keys)
    padded = np.resize(keys, (bucket(len(keys)), keys.shape[1]))
    bases, steps = compilation.run(_starts_jit, padded, static=(n_points, size))
    return list(zip(np.asarray(bases)[: len(keys)], np.asarray(steps)[: len(keys)]))


def _cone_search(obj, model, held, key, size, mode, max_iter, start=None):
    """One restart of the general case on the host: Qhull per iteration, JAX classification.
    held: _held(obj, model), shared by every restart (one device copy of the surface); start:
    _restart_starts' for its key, when the caller has it."""
    n_points = obj.n_points
    base, step_key = _restart_starts([key], n_points, size)[0] if start is None else start
    explored = np.zeros(n_points, bool)
    iteration = 0
    while True:
        c1, c2 = classify_against_cone(obj, model, base, mode, held)
        explored |= c1
        if c2.any():
            return base, c2, iteration, FOUND
        if explored.all():
            return base, c2, iteration, EXHAUSTED
        if iteration >= max_iter:
            return base, c2, iteration, MAX_ITER
        # _replace_nearest: the mean wrenches are the table's rows' means, bit for bit
        new = int(
            compilation.run(_replacement_jit, step_key, np.int64(iteration), jnp.asarray(~explored))
        )
        means = point_wrenches(obj, model, np.append(base, new)).mean(axis=1)
        slot = compilation.run(_nearest_jit, jnp.asarray(means[:-1]), jnp.asarray(means[-1]))
        base = base.copy()
        base[int(slot)] = new
        iteration += 1


def fc_possible(obj, model) -> bool:
    """Whether the origin is strictly inside the hull of all of Ω's wrenches.

    Any FC grasp needs it. True exactly when the wrenches span R^6 and strictly positive weights
    balance them (_balanced). The hull of a subset lies inside the hull of all, so the LP first
    runs on the support points of SUPPORT_DIRECTIONS fixed directions (hull vertices that surround
    the origin when anything does), and on every wrench only when that small LP says no. The
    rank test and the support points come from one pass over the wrenches, block by block
    (contact.wrench_blocks): the table of all of them is built only for that last LP.
    """
    spans, support = _rank_and_support(obj, model, _SUPPORT_DIRECTIONS)
    if not spans:
        return False
    return (len(support) > 6 and _balanced(support)) or _balanced(
        object_wrenches(obj, model).reshape(-1, 6)
    )


def _rank_and_support(obj, model, directions):
    """Whether Ω's wrenches span R^6, and the wrenches that maximise d·w for each of the (D, 6)
    directions (each once, in order of their place in the table; the first of equal maxima).

    One pass over the wrenches, block by block, finds the support points and the sum of squares
    of all the wrenches, |W|_F². The support points are rows of W, so W's singular values are
    at least theirs (interlacing), and |W|_F is at least W's largest: when the support points'
    smallest singular value exceeds RANK_RTOL |W|_F, the rank test of W (rank() on all of it)
    says 6. Only otherwise does a second pass build R of W's QR factorisation (R of [R; next
    block]: R has W's singular values) for that test itself.
    """
    best = np.full(len(directions), -np.inf)
    index = np.zeros(len(directions), np.int64)
    rows = np.zeros((len(directions), 6))
    every = np.arange(len(directions))
    squares = 0.0
    for start, w in wrench_blocks(obj, model):
        flat = w.reshape(-1, 6)
        squares += float(np.einsum("ij,ij->", flat, flat))
        values = directions @ flat.T  # (D, block)
        top = np.argmax(values, axis=1)
        better = values[every, top] > best
        best[better] = values[every, top][better]
        index[better] = start * w.shape[1] + top[better]
        rows[better] = flat[top[better]]
    _, first = np.unique(index, return_index=True)
    support = rows[first]
    if len(support) >= 6:
        smallest = np.linalg.svd(support, compute_uv=False)[5]
        if smallest > RANK_RTOL * np.sqrt(squares):
            return True, support
    r = np.zeros((0, 6))
    for _, w in wrench_blocks(obj, model):
        r = np.linalg.qr(np.vstack([r, w.reshape(-1, 6)]), mode="r")
    return rank(r) == 6, support


def _fixed_directions(count, seed=0):
    """(count, 6) unit directions: the 12 signed axes, then seeded random ones."""
    axes = np.concatenate([np.eye(6), -np.eye(6)])
    rest = np.random.default_rng(seed).normal(size=(count - len(axes), 6))
    return np.concatenate([axes, rest / np.linalg.norm(rest, axis=1, keepdims=True)])


_SUPPORT_DIRECTIONS = _fixed_directions(SUPPORT_DIRECTIONS)


def _balanced(w) -> bool:
    """Whether strictly positive weights on the (k, 6) wrenches w sum them to zero: with
    λ = μ + t (μ >= 0), maximise t subject to W^T λ = 0, Σλ = 1 (HiGHS)."""
    from scipy.optimize import linprog

    k = len(w)
    cost = np.zeros(k + 1)
    cost[-1] = -1.0  # variables (μ_1..μ_k, t)
    a_eq = np.zeros((7, k + 1))
    a_eq[:6, :k] = w.T
    a_eq[:6, k] = w.sum(axis=0)
    a_eq[6, :k] = 1.0
    a_eq[6, k] = k
    b_eq = np.zeros(7)
    b_eq[6] = 1.0
    res = linprog(
        cost, A_eq=a_eq, b_eq=b_eq, bounds=[(0, None)] * k + [(None, None)], method="highs"
    )
    return bool(res.status == 0 and -res.fun > CLASSIFY_TOL / k)


# One LP per object and model, not per call: at 250k points it takes longer than a restart.
# (GraspObject arrays are read-only, so the answer cannot go stale.)
_FC_POSSIBLE = weakref.WeakKeyDictionary()


def fc_possible_cached(obj, model):
    """fc_possible, answered once per object and model (and kept: _fc_possible_kept)."""
    answers = _FC_POSSIBLE.setdefault(obj, {})
    if model not in answers:
        answers[model] = _fc_possible_kept(obj, model)
    return answers[model]


def _fc_possible_kept(obj, model):
    """fc_possible, kept in the persistent cache when it is on (fc_possible/ in its folder,
    under a hash of the wrenches' inputs): a new process on the same object then needs no LP,
    and does not import SciPy's optimiser (0.35 s of a command's start) for it."""
    folder = compilation.persistent_folder()
    if folder is None:
        return fc_possible(obj, model)
    digest = hashlib.sha256(b"fc-possible-1\0" + compilation.source_digest().encode())
    digest.update(repr((model.mu, model.cone_edges if model.mu else 0, obj.torque_scale)).encode())
    for array in (obj.points, obj.normals, obj.center):
        digest.update(np.ascontiguousarray(array).tobytes())
    path = os.path.join(folder, "fc_possible", f"{digest.hexdigest()[:32]}.npz")
    return bool(
        cached_arrays(path, lambda: {"possible": np.array(fc_possible(obj, model))})["possible"]
    )


@compilation.x64
def find_fc_grasps(
    obj: GraspObject,
    model: ContactModel,
    *,
    restarts: int = 64,
    seed: int = 0,
    mode: str = "any",
    max_iter: int = 1000,
    first_restart: int = 0,
) -> FCResult:
    """Algorithm 1 over many random restarts.

    Args:
      obj: a GraspObject; model: a ContactModel.
      restarts: R, number of independent restarts.
      seed: restart i draws from (seed, first_restart + i) only, so it gives the same result
        alone, in any batch or in chunks.
      mode: frictional rule for a contact in C2: "any" of its cone-edge wrenches (the paper's)
        or "all" of them (conservative). The same without friction.
      max_iter: most replacements in S per restart.
      first_restart: the index of the first restart (to run a larger batch in chunks).
    Returns:
      FCResult.

    Examples:
      >>> import jaxgrasp as jg
      >>> fc = jg.find_fc_grasps(jg.load_object("knight"), jg.ContactModel(7), restarts=4)
      >>> fc.grasps.shape
      (4, 7)
    """
    restarts = check_count(restarts, "restarts")
    max_iter = check_count(max_iter, "max_iter", minimum=0)
    check_choice(mode, "mode", MODES)
    n = model.fingers
    if obj.n_points < n:
        raise InputError(f"{n} fingers need at least {n} points, the object has {obj.n_points}")
    keys = restart_keys(int(seed), int(first_restart), restarts)
    if not fc_possible_cached(obj, model):
        return _nothing(restarts, n)
    if model.simplex:
        table = object_wrenches(obj, model)
        base, completions, iterations, status = _simplex_restarts(table, keys, max_iter)
    else:
        base, completions, iterations, status = _cone_restarts(
            obj, model, keys, n - 1, mode, max_iter
        )
    return _assemble(base, completions, iterations, status, keys)


def _simplex_restarts(table, keys, max_iter):
    """Seven frictionless fingers: every restart in the JAX loop, in chunks on every core."""
    n_points = table.shape[0]
    wrenches = jnp.asarray(pad_points(table[:, 0, :].T).T)
    # Each restart returns an (N,) mask of completions: blocks of restarts keep the masks
    # held at once under MASK_BUDGET entries, whatever R and N.
    block = max(RESTART_CHUNK * batching.WORKERS, MASK_BUDGET // n_points)
    parts, completions = [], []
    for start in range(0, len(keys), block):
        *part, c2 = batching.map_chunks(
            lambda k, on: compilation.run(
                _simplex_chunk, wrenches, k, on, static=(max_iter, n_points)
            ),
            np.asarray(keys[start : start + block]),
        )
        parts.append(part)
        completions += [np.flatnonzero(row) for row in c2]
    base, iterations, status = (np.concatenate(x) for x in zip(*parts))
    return base, completions, iterations, status


def _cone_restarts(obj, model, keys, size, mode, max_iter):
    """Every other model: one host loop per restart (Qhull per iteration), on every core
    (helper processes for many restarts: the loops hold the GIL much of the time, and two
    threads ran 100 restarts of the knight with four fingers only 1.45 times faster than one)."""
    _HELD[:] = [(obj, model), _held(obj, model)]  # for this process; helpers make theirs
    # Every restart's start made here (one kernel for all): the first S's kernel does not
    # serialise for the helpers (compilation.portable_kernels), which compiled it anew, 0.4 s
    # each, and the split of the key was 0.19 s of a helper's first restart.
    keys = np.asarray(keys)
    starts = _restart_starts(keys, obj.n_points, size)
    # The replacement's two kernels, which only restarts that go on past their first S need:
    # made here ahead, they reach the helpers of later calls with the others (a helper that
    # met them first compiled them, 0.5-0.7 s in the middle of a run).
    compilation.prefetch(
        _replacement_jit,
        jax.ShapeDtypeStruct((2,), jnp.uint32),
        jax.ShapeDtypeStruct((), jnp.int64),
        jax.ShapeDtypeStruct((obj.n_points,), jnp.bool_),
    )
    rows = jax.ShapeDtypeStruct((size, 6), jnp.float64)
    compilation.prefetch(_nearest_jit, rows, jax.ShapeDtypeStruct((6,), jnp.float64))
    try:
        runs = batching.spread(
            _cone_restart,
            (obj, model, size, mode, max_iter),
            list(zip(keys, starts)),
            lambda: progress.report(1),
        )
    finally:
        _HELD[:] = [None, None]
    base, c2, iterations, status = (np.array(x) for x in zip(*runs))
    return base, [np.flatnonzero(row) for row in c2], iterations, status


_HELD = [None, None]  # ((object, model), _held(object, model)) of the run in progress


def _held(obj, model):
    """What every classification of a run reads: the object's _Surface (on the device), and
    the polygon form of its wrenches for the screen (cone_screen.screen_form; None for three
    fingers, whose flat screen is another, or more than eight cone edges)."""
    # (imported here: numba, which it compiles with, imports SciPy, and importing jaxgrasp
    # imports neither: each command pays for its imports)
    from jaxgrasp._src import cone_screen

    form = None if model.fingers <= 3 else cone_screen.screen_form(obj, model)
    return _surface(obj), form


def _cone_restart(shared, item):
    """One restart of the cone search; shared = (obj, model, size, mode, max_iter), item =
    (its key, _restart_starts')."""
    obj, model, size, mode, max_iter = shared
    key, start = item
    with jax.enable_x64(True):
        run = _HELD[0]
        if run is None or run[0] is not obj or run[1] != model:  # a helper's first restart
            _HELD[:] = [(obj, model), _held(obj, model)]
        return _cone_search(obj, model, _HELD[1], key, size, mode, max_iter, start)


def _assemble(base, completions, iterations, status, keys):
    """The FCResult, with each found restart's grasp: its base plus a uniform completion, seeded
    by the restart's own key."""
    found, key_words = status == FOUND, np.asarray(keys, np.uint32)
    grasps = np.full((len(status), base.shape[1] + 1), -1, np.int64)
    for r in np.flatnonzero(found):
        pick = np.random.default_rng(key_words[r]).integers(len(completions[r]))
        grasps[r] = np.append(base[r], completions[r][pick])
    return FCResult(
        found,
        grasps,
        base.astype(np.int64),
        completions,
        iterations.astype(np.int64),
        np.array([STATUS_NAMES[int(s)] for s in status]),
    )


def _nothing(restarts, n):
    return FCResult(
        np.zeros(restarts, bool),
        np.full((restarts, n), -1, np.int64),
        np.full((restarts, n - 1), -1, np.int64),
        [np.zeros(0, np.int64) for _ in range(restarts)],
        np.zeros(restarts, np.int64),
        np.array([STATUS_NAMES[NO_FC_POSSIBLE]] * restarts),
    )
