"""Algorithm 2: improve an FC grasp to a local optimum of the largest-ball quality.

Each iteration finds the facet F_Q of the grasp's hull nearest the origin, and tries every grasp
that replaces a contact of F_Q by a point beyond F_Q (Ω_C). A better one becomes the grasp:
"best" takes the best candidate, "first" the first that improves. It stops when none improves.

Seven frictionless contacts (here): the hull is a simplex with barycentric rows (a_k, b_k), and
replacing vertex j by w is a rank-one change of M, so every candidate's quality follows in O(7)
from β(w) = A w + b (Sherman–Morrison): no hull and no inverse per candidate. The loop runs in
JAX, vmapped over restarts. Other models: `jaxgrasp.alg2_hull` (Qhull with support bounds).
"""

from __future__ import annotations

import functools
import typing

import jax
import jax.numpy as jnp
import numpy as np

from jaxgrasp import _jax
from jaxgrasp._tolerances import CLASSIFY_TOL, FC_TOL, IMPROVE_RTOL
from jaxgrasp.contact import ContactModel, object_wrenches
from jaxgrasp.errors import InputError
from jaxgrasp.quality import check_grasps, grasp_qualities, simplex_facets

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


def candidate_qualities(b, beta, gram, vertices):
    """Quality of every grasp that swaps one simplex vertex for a new wrench (rank-one update).

    Replacing v_j by w changes column j of M; with β = β(w), Sherman–Morrison gives the new rows
    row'_j = row_j / β_j and row'_k = row_k - (β_k / β_j) row_j, hence the new origin coordinates
    b' and squared norms |a'|^2 from b, the Gram matrix of the a_k, and β alone.

    Args:
      b: (7,) origin coordinates of the current simplex; gram: (7, 7) a a^T of its rows a_k.
      beta: (P, 7) β_k(w) of P candidate wrenches.
      vertices: (J,) int, the vertices j that may be replaced.
    Returns:
      (P, J) quality of the grasp with vertex vertices[c] replaced by candidate p; 0 when not FC.
    """
    bj = beta[:, vertices]                                         # (P, J) β_j(w)
    usable = jnp.abs(bj) > CLASSIFY_TOL                            # else the new M is singular
    inv = 1.0 / jnp.where(usable, bj, 1.0)
    r = beta[:, None, :] * inv[:, :, None]                         # (P, J, 7) β_k / β_j
    own = jnp.arange(7)[None, :] == vertices[:, None]              # (J, 7): k == j
    b_new = jnp.where(own, (b[vertices][None, :] * inv)[:, :, None],
                      b[None, None, :] - r * b[vertices][None, :, None])
    gjj = jnp.diag(gram)
    gj = gram[vertices]                                            # (J, 7) G_jk
    norm2 = jnp.where(own, (gjj[vertices][None, :] * inv ** 2)[:, :, None],
                      gjj[None, None, :] - 2 * r * gj[None] + r ** 2 * gjj[vertices][None, :, None])
    fc = jnp.all(b_new > 0, axis=-1) & usable
    q2 = jnp.min(b_new ** 2 / jnp.maximum(norm2, 1e-300), axis=-1)  # squared: one sqrt per swap
    q = jnp.sqrt(q2)
    return jnp.where(fc & (q > FC_TOL), q, 0.0)


class _State(typing.NamedTuple):
    grasp: jax.Array      # (7,) int
    quality: jax.Array    # ()
    iteration: jax.Array  # () int
    done: jax.Array       # () bool
    history: jax.Array    # (max_iter + 1,)


def _simplex_optimize(wrenches, grasp, active, first, max_iter):
    """One restart: wrenches (N, 6), grasp (7,) FC. Returns the final _State."""
    n_points = wrenches.shape[0]

    def current(g):
        a, b, ok = simplex_facets(wrenches[g])
        dist = b / jnp.linalg.norm(a, axis=1)
        return a, b, dist, ok & jnp.all(b > 0)

    def body(state):
        a, b, dist, _ = current(state.grasp)
        q_idx = jnp.argmin(dist)
        beta = wrenches @ a.T + b                                  # (N, 7): all points at once
        in_grasp = jnp.zeros(n_points, bool).at[state.grasp].set(True)
        beyond = (beta[:, q_idx] < -CLASSIFY_TOL) & ~in_grasp     # Ω_C
        vertices = jnp.delete(jnp.arange(7), q_idx, assume_unique_indices=True)  # F_Q's six
        scores = candidate_qualities(b, beta, a @ a.T, vertices)   # (N, 6)
        scores = jnp.where(beyond[:, None], scores, 0.0)
        better = scores > state.quality * (1 + IMPROVE_RTOL)
        # Row first, then column: XLA's argmax over all N*6 scores at once is several times
        # slower than these two short ones.
        point = jnp.where(first, jnp.argmax(jnp.any(better, axis=1)),
                          jnp.argmax(jnp.max(scores, axis=1)))
        column = jnp.where(first, jnp.argmax(better[point]), jnp.argmax(scores[point]))
        improved = better[point, column]
        grasp = jnp.where(improved, state.grasp.at[vertices[column]].set(point), state.grasp)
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
def _simplex_chunk(first, max_iter, wrenches, grasps, active):
    """A chunk of restarts one after another (lax.map), not vmapped: each stops at its own
    optimum instead of iterating until the slowest of the batch is done."""
    return jax.lax.map(lambda x: _simplex_optimize(wrenches, x[0], x[1], first, max_iter),
                       (grasps, active))


@_jax.x64
def optimize(obj, model: ContactModel, grasps, strategy="best", max_iter=200) -> OptResult:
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
    """
    if strategy not in STRATEGIES:
        raise InputError(f"strategy must be 'best' or 'first', got {strategy!r}")
    max_iter = _jax.check_count(max_iter, "max_iter", minimum=0)
    g = check_grasps(obj, model, grasps, allow_missing=True).reshape(-1, model.fingers)
    table = object_wrenches(obj, model)
    live = np.flatnonzero(g[:, 0] >= 0)
    out = g.copy()
    quality = np.zeros(len(g))
    iterations = np.zeros(len(g), np.int64)
    histories = [np.zeros(1) for _ in range(len(g))]
    if len(live) and model.simplex:
        wrenches = jnp.asarray(table[:, 0, :])
        static = (strategy == "first", int(max_iter))
        finals = _jax.map_chunks(lambda rows, active: _jax.run(
            _simplex_chunk, wrenches, rows, active, static=static), g[live])
        out[live] = finals.grasp
        iterations[live] = finals.iteration
        for i, r in enumerate(live):
            histories[r] = finals.history[i, :iterations[r] + 1]
    elif len(live):
        from jaxgrasp.alg2_hull import hull_optimize
        runs = _jax.thread_map(
            lambda grasp: hull_optimize(table, grasp, strategy == "first", int(max_iter)), g[live])
        for r, (grasp, history) in zip(live, runs):
            out[r], histories[r] = grasp, history
            iterations[r] = len(history) - 1
    quality[live] = grasp_qualities(obj, model, out[live], table)
    initial = np.array([h[0] for h in histories])
    width = max((len(h) for h in histories), default=1)
    padded = np.full((len(g), width), np.nan)
    for r, h in enumerate(histories):
        padded[r, :len(h)] = h
        padded[r, len(h) - 1] = quality[r]  # the final entry is the exact final quality
    shape = np.shape(grasps)[:-1]
    return OptResult(out.reshape(np.shape(grasps)), quality.reshape(shape),
                     initial.reshape(shape), iterations.reshape(shape),
                     padded.reshape(shape + (width,)))
