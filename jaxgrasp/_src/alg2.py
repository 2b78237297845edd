"""Algorithm 2: improve an FC grasp to a local optimum of the largest-ball quality.

Each iteration finds the facet F_Q of the grasp's hull nearest the origin, and tries every grasp
that replaces a contact of F_Q by a point beyond F_Q (Ω_C). A better one becomes the grasp:
"best" takes the best candidate, "first" the first that improves. It stops when none improves.

Seven frictionless contacts (here): the hull is a simplex with barycentric rows (a_k, b_k), and
replacing vertex j by w is a rank-one change of M, so every candidate's quality follows in O(7)
from β(w) = A w + b (Sherman–Morrison): no hull and no inverse per candidate. The loop runs in
JAX (lax.while_loop), restarts one after another in chunks (lax.map). Other models:
`jaxgrasp.alg2_hull` (Qhull with support bounds).
"""

from __future__ import annotations

import functools
import typing
import weakref

import jax
import jax.numpy as jnp
import numpy as np
from numpy.typing import ArrayLike

from jaxgrasp._src import batching, compilation, progress, swap_blocks
from jaxgrasp._src.checks import check_choice, check_count, check_grasps
from jaxgrasp._src.contact import ContactModel, object_wrenches
from jaxgrasp._src.objects import GraspObject
from jaxgrasp._src.quality import grasp_qualities, prefetch_simplex_qualities, simplex_facets
from jaxgrasp._src.sizes import RESTART_CHUNK, SWAP_BLOCKS_FROM, pad_points
from jaxgrasp._src.swap_blocks import block_choice, tie_rule
from jaxgrasp._src.tolerances import CLASSIFY_TOL, FC_TOL, IMPROVE_RTOL

STRATEGIES = ("best", "first")


class OptResult(typing.NamedTuple):
    """Algorithm 2 over R grasps of n fingers.

    Attributes:
      grasps: (R, n) int, the locally optimal grasps (-1 rows stay -1).
      quality: (R,) float64, their largest-ball quality.
      initial_quality: (R,) float64, the quality of the grasps given.
      iterations: (R,) int, swaps made.
      history: (R, L) float64, quality at each iteration, initial first and final last, NaN after.
    """

    grasps: np.ndarray
    quality: np.ndarray
    initial_quality: np.ndarray
    iterations: np.ndarray
    history: np.ndarray


def swap_qualities(a, b, columns):
    """The squared quality of the grasp that swaps a new wrench w into the simplex, for every
    candidate w beyond F_Q (Ω_C), and the vertex it replaces.

    Replacing v_j by w changes column j of M; with β(w) = A w + b, Sherman–Morrison gives the
    new rows row'_j = row_j / β_j and row'_k = row_k - (β_k / β_j) row_j. Multiplied through by
    β_j, facet k of the new simplex has offset b_k β_j - β_k b_j and normal β_j a_k - β_k a_j,
    so its squared distance is (b_k β_j - β_k b_j)^2 / |β_j a_k - β_k a_j|^2, from b, the Gram
    matrix of the a_k, and β alone: no hull and no inverse per candidate. The new grasp is FC
    when every new offset is positive, that is when β_j / b_j > β_k / b_k for every k ≠ j (all
    b_k > 0): so at most one swap per candidate is FC, the one with the largest β_j / b_j, and
    only its six facets are scored. The facet opposite w is the old facet opposite v_j, so its
    fraction b_j^2 / |a_j|^2 is the same for every w: swaps bound by it tie exactly, bit for bit,
    and the tie rule decides.

    Candidates run along the minor axis and the loops over vertices are unrolled, so that XLA
    makes one fused loop over the points. Minima compare fractions by cross-multiplying, and the
    only division is the last: one per point (a division per (j, k), r = β_k / β_j, made XLA
    split the kernel into a dozen loops that each recomputed β).

    Args:
      a: (7, 6), b: (7,) the rows β_k(x) = a_k·x + b_k of the current simplex, ordered so that
        row 6 is F_Q (the vertex that stays).
      columns: (6, P) candidate wrenches.
    Returns:
      (P,) squared qualities, 0 where w is not beyond F_Q or the swap is not FC; (P,) int32 the
      vertex j < 6 that w replaces.
    """
    g = jnp.sum(a * a, axis=1)
    gram = a @ a.T
    beta = [sum(a[k, i] * columns[i] for i in range(6)) + b[k] for k in range(7)]
    inv_b = 1.0 / b
    ratio, vertex = beta[0] * inv_b[0], jnp.zeros(columns.shape[1], jnp.int32)
    for v in range(1, 6):
        r = beta[v] * inv_b[v]
        vertex = jnp.where(r > ratio, v, vertex)
        ratio = jnp.maximum(r, ratio)
    is_vertex = [vertex == v for v in range(6)]

    def pick(values):  # per candidate: values[vertex]
        out = values[0]
        for v in range(1, 6):
            out = jnp.where(is_vertex[v], values[v], out)
        return out

    bj, gj, beta_j = pick(b[:6]), pick(g[:6]), pick(beta[:6])
    # The grasp's own vertices have β_q = 0 or 1 and are never beyond F_Q, nor is the zero
    # padding of sizes.pad_points (β_q = b_q > 0). β_j ≈ 0 would make the new M singular.
    fc = (beta[6] < -CLASSIFY_TOL) & (beta_j > CLASSIFY_TOL)
    num, den = bj * bj, gj  # the facet opposite w
    for k in range(7):
        offset = b[k] * beta_j - beta[k] * bj
        d2 = jnp.maximum(
            gj * beta[k] * beta[k]
            - 2 * pick(gram[:6, k]) * beta_j * beta[k]
            + g[k] * beta_j * beta_j,
            1e-300,
        )
        n2 = offset * offset
        smaller = n2 * den < num * d2
        if k < 6:  # facet k of the new simplex, unless k is the vertex replaced
            fc &= is_vertex[k] | (offset > 0)
            smaller &= ~is_vertex[k]
        else:
            fc &= offset > 0
        num, den = jnp.where(smaller, n2, num), jnp.where(smaller, d2, den)
    q2 = jnp.where(fc, num, 0.0) / den  # fc inside the division: XLA then fuses all of it
    return jnp.where(q2 > FC_TOL**2, q2, 0.0), vertex


def _scores(a, b, columns):
    return swap_qualities(a, b, columns)[0]


@compilation.traced_tree
class _State(typing.NamedTuple):
    grasp: jax.Array  # (7,) int
    quality: jax.Array  # ()
    iteration: jax.Array  # () int
    done: jax.Array  # () bool
    history: jax.Array  # (max_iter + 1,)


def _simplex_optimize(wrenches_t, blocks, grasp, active, first, max_iter):
    """One restart: wrenches_t (6, N) padded by sizes.pad_points, grasp (7,) FC; blocks: the
    object's SwapBlocks, or None to score every point. Returns the final _State."""
    n = wrenches_t.shape[1]

    def current(g):
        a, b, ok = simplex_facets(wrenches_t[:, g].T)
        dist = b / jnp.linalg.norm(a, axis=1)
        return a, b, dist, ok & jnp.all(b > 0)

    def body(state):
        a, b, dist, _ = current(state.grasp)
        q_idx = jnp.argmin(dist)
        # F_Q's six vertices first, then q: the loops over replaceable vertices are static.
        order = jnp.append(jnp.arange(6) + (jnp.arange(6) >= q_idx), q_idx)
        a, b = a[order], b[order]
        floor = (state.quality * (1 + IMPROVE_RTOL)) ** 2
        # The tie rule, for both strategies: the lowest point index (a point has one FC swap).
        # "first" takes the first improving swap, "best" the first within TIE_RTOL of the best
        # (squared qualities here), so that rounding differences between builds rarely matter.
        if blocks is None:
            point = tie_rule(swap_qualities(a, b, wrenches_t)[0], jnp.arange(n), floor, first, n)
        else:  # the same point, from the blocks where a swap may improve
            point = block_choice(_scores, a, b, floor, blocks, first, n)
        # A contact never replaces itself: in a badly conditioned simplex rounding can put the
        # grasp's own point beyond F_Q, and such a "swap" would change nothing, max_iter times.
        improved = (point < n) & ~jnp.any(state.grasp == point)
        point = jnp.minimum(point, n - 1)
        _, vertex = swap_qualities(a, b, jax.lax.dynamic_slice_in_dim(wrenches_t, point, 1, 1))
        column = order[vertex[0]]
        grasp = jnp.where(improved, state.grasp.at[column].set(point), state.grasp)
        # The accepted grasp's quality is recomputed from its own inverse, not the update.
        _, _, new_dist, _ = current(grasp)
        quality = jnp.where(improved, jnp.min(new_dist), state.quality)
        iteration = state.iteration + improved.astype(state.iteration.dtype)
        done = ~improved | (iteration >= max_iter)
        history = state.history.at[iteration].set(quality)
        return _State(grasp, quality, iteration, done, history)

    _, _, dist, fc = current(grasp)
    q0 = jnp.where(fc, jnp.min(dist), 0.0)
    history = jnp.full(max_iter + 1, jnp.nan).at[0].set(q0)
    init = _State(grasp, q0, jnp.zeros((), jnp.int64), ~active | ~fc | (max_iter == 0), history)
    return jax.lax.while_loop(lambda s: ~s.done, body, init)


@functools.partial(jax.jit, static_argnums=(0, 1))
def _simplex_chunk(first, max_iter, wrenches_t, blocks, grasps, active):
    """A chunk of restarts one after another (lax.map), not vmapped: each stops at its own
    optimum instead of iterating until the slowest of the batch is done."""
    return jax.lax.map(
        lambda x: _simplex_optimize(wrenches_t, blocks, x[0], x[1], first, max_iter),
        (grasps, active),
    )


@compilation.x64
def optimize(
    obj: GraspObject,
    model: ContactModel,
    grasps: ArrayLike,
    *,
    strategy: str = "best",
    max_iter: int = 200,
) -> OptResult:
    """Algorithm 2 from each initial grasp.

    Args:
      obj: a GraspObject; model: a ContactModel.
      grasps: (R, fingers) or (fingers,) int initial grasps; rows of -1 (no grasp) pass through.
        A grasp that is not force closure is returned unchanged with quality 0.
      strategy: "best" (the best candidate of each iteration) or "first" (the first improving
        one found: in order of point index for seven frictionless fingers, in order of the
        quality bound otherwise).
      max_iter: most swaps per grasp.
    Returns:
      OptResult.

    Examples:
      >>> import jaxgrasp as jg
      >>> obj, model = jg.load_object("knight"), jg.ContactModel(7)
      >>> opt = jg.optimize(obj, model, jg.find_fc_grasps(obj, model, restarts=4).grasps)
      >>> bool((opt.quality >= opt.initial_quality).all())
      True
    """
    check_choice(strategy, "strategy", STRATEGIES)
    max_iter = check_count(max_iter, "max_iter", minimum=0)
    g = check_grasps(obj, model, grasps, allow_missing=True).reshape(-1, model.fingers)
    table = object_wrenches(obj, model)
    live = np.flatnonzero(g[:, 0] >= 0)
    finals, histories = g.copy(), [np.zeros(1) for _ in range(len(g))]
    if len(live):
        if model.simplex:
            prefetch_simplex_qualities(table)  # loads beside the run, which needs it after
            run = functools.partial(_simplex_restarts, blocks=_swap_blocks(obj, table))
        else:
            run = _hull_restarts
        finals[live], live_histories = run(table, g[live], strategy == "first", max_iter)
        for r, history in zip(live, live_histories):
            histories[r] = history
    quality = np.zeros(len(g))
    if model.simplex and len(live):
        # The kernel's own qualities come from a 7x7 inverse; the reported initial and final
        # ones from the quality kernel, as jg.quality gives them, so that a grasp no swap
        # improved keeps exactly its quality.
        quality[live] = grasp_qualities(obj, model, finals[live], table)
        for r, q in zip(live, grasp_qualities(obj, model, g[live], table)):
            histories[r][0] = q
    else:
        # The hull path's history already holds ball_radius(hull(...)) of its grasps, the very
        # computation jg.quality makes for a force-closure grasp (and 0 for the others).
        quality[live] = [histories[r][-1] for r in live]
    return _assemble(finals, quality, histories, np.shape(grasps))


def _simplex_restarts(table, grasps, first, max_iter, blocks=None):
    """Seven frictionless fingers: every restart in the JAX loop, in chunks on every core.
    blocks: SwapBlocks of the table (NumPy), or None to score every point each iteration."""
    wrenches_t, blocks = jax.tree_util.tree_map(jnp.asarray, _simplex_inputs(table, blocks))
    finals = batching.map_chunks(
        lambda rows, active: compilation.run(
            _simplex_chunk, wrenches_t, blocks, rows, active, static=(first, max_iter)
        ),
        grasps,
    )
    histories = [h[: k + 1].copy() for h, k in zip(finals.history, finals.iteration)]
    return finals.grasp, histories


def _simplex_inputs(table, blocks):
    """_simplex_chunk's object arguments as NumPy: (6, N) wrenches padded by sizes.pad_points,
    and the SwapBlocks (or None)."""
    return pad_points(np.ascontiguousarray(table[:, 0, :].T)), blocks


@compilation.x64
def prefetch(obj: GraspObject, model: ContactModel, strategy: str, max_iter: int) -> None:
    """Starts loading the kernels that optimize(obj, model, ..., strategy=strategy,
    max_iter=max_iter) will run for a frictionless (simplex) model, in the background
    (compilation.prefetch): seven fingers' Algorithm 2 and qualities (one kernel each).
    synthesize calls it before Algorithm 1, beside which their loading (0.3-0.5 s from the
    persistent cache) runs. (Frictional models have nothing to load ahead: their Algorithm 2
    is compiled loops (numba), which load on first use.)"""
    table = object_wrenches(obj, model)
    inputs = _simplex_inputs(table, _swap_blocks(obj, table))
    inputs = jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), inputs)
    rows = jax.ShapeDtypeStruct((RESTART_CHUNK, model.fingers), jnp.int64)
    active = jax.ShapeDtypeStruct((RESTART_CHUNK,), jnp.bool_)
    static = (strategy == "first", max_iter)
    compilation.prefetch(_simplex_chunk, *inputs, rows, active, static=static)
    prefetch_simplex_qualities(table)


# Each object's SwapBlocks, built once (GraspObject arrays are read-only: they cannot go stale).
_SWAP_BLOCKS = weakref.WeakKeyDictionary()


def _swap_blocks(obj, table):
    """The object's SwapBlocks (seven frictionless fingers have one table per object), or None
    below SWAP_BLOCKS_FROM points; kept in the persistent cache when it is on."""
    if obj.n_points < SWAP_BLOCKS_FROM:
        return None
    if obj not in _SWAP_BLOCKS:
        folder = compilation.persistent_folder()
        wrenches = table[:, 0, :]
        _SWAP_BLOCKS[obj] = (
            swap_blocks.build(wrenches)
            if folder is None
            else swap_blocks.cached_build(wrenches, folder)
        )
    return _SWAP_BLOCKS[obj]


def _hull_restarts(table, grasps, first, max_iter):
    """Every other model: one host loop per restart (Qhull with support bounds), on every core
    (helper processes for many restarts: the loops hold the GIL most of the time)."""
    from jaxgrasp._src.alg2_hull import bound_tables

    _TABLES[:] = [table, bound_tables(table)]  # for this process's threads; helpers make theirs
    try:
        runs = batching.spread(
            _hull_restart, (table, first, max_iter), grasps, lambda: progress.report(1)
        )
    finally:
        _TABLES[:] = [None, None]  # not held after the call (hundreds of MB at 330k points)
    return np.array([grasp for grasp, _ in runs]), [history for _, history in runs]


_TABLES = [None, None]  # (table, its bound_tables) of the run in progress


def _hull_restart(shared, grasp):
    """One restart of the hull path; shared = (table, first, max_iter)."""
    from jaxgrasp._src.alg2_hull import bound_tables, hull_optimize

    table, first, max_iter = shared
    with jax.enable_x64(True):
        if _TABLES[0] is not table:  # a helper process: its first restart makes them
            _TABLES[:] = [table, bound_tables(table)]
        return hull_optimize(table, grasp, first, max_iter, _TABLES[1])


def _assemble(finals, quality, histories, shape):
    """The OptResult in the shape the grasps came in; the last entry of each history is the exact
    final quality."""
    iterations = np.array([len(h) - 1 for h in histories], np.int64)
    initial = np.array([h[0] for h in histories])
    width = max((len(h) for h in histories), default=1)
    padded = np.full((len(finals), width), np.nan)
    for r, h in enumerate(histories):
        padded[r, : len(h)] = h
        padded[r, len(h) - 1] = quality[r]
    lead = shape[:-1]
    return OptResult(
        finals.reshape(shape),
        quality.reshape(lead),
        initial.reshape(lead),
        iterations.reshape(lead),
        padded.reshape(lead + (width,)),
    )
