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


def candidate_qualities(a, b, beta, gram):
    """Quality of every grasp that swaps one simplex vertex for a new wrench (rank-one update).

    Replacing v_j by w changes column j of M; with β = β(w), Sherman–Morrison gives the new rows
    row'_j = row_j / β_j and row'_k = row_k - (β_k / β_j) row_j, hence the new origin coordinates
    b' and norms |a'| from b, the Gram matrix of the a_k, and β alone.

    Args:
      a: (7, 6), b: (7,) barycentric rows of the current simplex.
      beta: (P, 7) β_k(w) of P candidate wrenches.
      gram: (7, 7) a a^T.
    Returns:
      (P, 7) quality of the grasp with vertex j replaced by candidate p; 0 when not FC.
    """
    del a
    bj = beta                                              # (P, j) β_j(w)
    safe = jnp.where(jnp.abs(bj) > CLASSIFY_TOL, bj, 1.0)
    r = beta[:, None, :] / safe[:, :, None]                # (P, j, k) β_k / β_j
    eye = jnp.eye(7, dtype=bool)
    b_new = jnp.where(eye, (b / safe)[:, :, None], b[None, None, :] - r * b[None, :, None])
    gjj = jnp.diag(gram)                                   # |a_j|^2
    norm2 = jnp.where(eye, (gjj / safe ** 2)[:, :, None],
                      gjj[None, None, :] - 2 * r * gram[None, :, :] + r ** 2 * gjj[None, :, None])
    dist = b_new / jnp.sqrt(jnp.maximum(norm2, 1e-300))
    fc = jnp.all(b_new > 0, axis=-1) & (jnp.abs(bj) > CLASSIFY_TOL)
    q = jnp.min(dist, axis=-1)
    return jnp.where(fc & (q > FC_TOL), q, 0.0)


class _State(typing.NamedTuple):
    grasp: jax.Array      # (7,) int
    quality: jax.Array    # ()
    iteration: jax.Array  # () int
    done: jax.Array       # () bool
    history: jax.Array    # (max_iter + 1,)


def _simplex_optimize(wrenches, grasp, first, max_iter):
    """One restart: wrenches (N, 6), grasp (7,) FC. Returns the final state."""
    n_points = wrenches.shape[0]

    def current(g):
        a, b, ok = simplex_facets(wrenches[g])
        dist = b / jnp.linalg.norm(a, axis=1)
        return a, b, dist, ok & jnp.all(b > 0)

    def body(state):
        a, b, dist, _ = current(state.grasp)
        q_idx = jnp.argmin(dist)
        beta = wrenches @ a.T + b                          # (N, 7): one product for all points
        in_grasp = jnp.zeros(n_points, bool).at[state.grasp].set(True)
        beyond = (beta[:, q_idx] < -CLASSIFY_TOL) & ~in_grasp          # Ω_C
        scores = candidate_qualities(a, b, beta, a @ a.T)
        allowed = beyond[:, None] & (jnp.arange(7) != q_idx)[None, :]  # vertices of F_Q
        scores = jnp.where(allowed, scores, 0.0).reshape(-1)
        better = scores > state.quality * (1 + IMPROVE_RTOL)
        pick = jnp.where(first, jnp.argmax(better), jnp.argmax(scores))
        improved = better[pick]
        point, vertex = pick // 7, pick % 7
        grasp = jnp.where(improved, state.grasp.at[vertex].set(point), state.grasp)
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
    init = _State(grasp, q0, jnp.zeros((), jnp.int64), ~fc | (max_iter == 0), history)
    return jax.lax.while_loop(lambda s: ~s.done, body, init)


@functools.partial(jax.jit, static_argnums=(0, 1))
def _simplex_batch(first, max_iter, wrenches, grasps):
    return jax.vmap(lambda g: _simplex_optimize(wrenches, g, first, max_iter))(grasps)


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
    if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or max_iter < 0:
        raise InputError(f"max_iter must be an integer >= 0, got {max_iter!r}")
    g = check_grasps(obj, model, grasps, allow_missing=True).reshape(-1, model.fingers)
    table = object_wrenches(obj, model)
    live = np.flatnonzero(g[:, 0] >= 0)
    out = g.copy()
    quality = np.zeros(len(g))
    iterations = np.zeros(len(g), np.int64)
    histories = [np.zeros(1) for _ in range(len(g))]
    if len(live) and model.simplex:
        final = _jax.run(_simplex_batch, jnp.asarray(table[:, 0, :]), jnp.asarray(g[live]),
                         static=(strategy == "first", int(max_iter)))
        out[live] = np.asarray(final.grasp)
        iterations[live] = np.asarray(final.iteration)
        history = np.asarray(final.history)
        for i, r in enumerate(live):
            histories[r] = history[i, :iterations[r] + 1]
    elif len(live):
        from jaxgrasp.alg2_hull import hull_optimize
        for r in live:
            out[r], histories[r] = hull_optimize(table, g[r], strategy == "first", int(max_iter))
            iterations[r] = len(histories[r]) - 1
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
