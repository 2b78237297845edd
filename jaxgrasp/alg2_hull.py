"""Algorithm 2 for hulls that are not simplices: frictional contacts, or more than seven.

A candidate (replace contact j of F_Q by point c) changes m wrenches at once, so its hull must
be recomputed. A cheap bound prunes most of them: the largest ball of CH(W) fits under every
supporting hyperplane, so Q(W) <= h_W(u) = max_{w in W} u·w for any unit u. With each point's
support on a few hundred directions computed in a jitted kernel, a candidate's bound is
min_u max(h_rest_j(u), h_c(u)). Candidates are tried in order of their bound, and Qhull runs only
while a bound can still beat the best exact quality found.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxgrasp import _jax
from jaxgrasp._tolerances import CLASSIFY_TOL, IMPROVE_RTOL, SCREEN_RTOL
from jaxgrasp.hull import closest_facet, hull, largest_ball, largest_ball_estimate


def _directions(table, grasp, facet_contacts, current_hull):
    """Unit directions for the bound: the current hull's facet normals and those of the hull
    without each contact of F_Q (the facets a candidate must push out to win). All of them:
    keeping only the nearest facets loosens the bound enough to cost 30x more exact hulls."""
    normals = [current_hull.equations[:, :6]]
    for j in facet_contacts:
        rest = hull(np.delete(table[grasp], j, axis=0).reshape(-1, 6))
        if rest is not None:
            normals.append(rest.equations[:, :6])
    # The hull without contact j keeps every facet of the current hull that avoids j's wrenches,
    # and Qhull's triangulation repeats the normal of a non-simplicial facet: drop repeats.
    normals = np.concatenate(normals)
    _, first = np.unique(np.round(normals, 9), axis=0, return_index=True)
    return normals[np.sort(first)]


_BOUND_BLOCK = 128  # divides 512; candidates per block: a block's (block, m, U) products stay small


@jax.jit
def _bounds_kernel(table, candidates, directions, rest):
    """Upper bounds on candidate qualities, min_u max(rest_j(u), h_c(u)).

    Args:
      table: (N, m, 6) wrenches; candidates: (C,) point indices, C a multiple of _BOUND_BLOCK.
      directions: (U, 6) unit directions; rest: (J, U) support of the grasp without contact j.
    Returns:
      (C, J) bounds. Blocks of candidates keep the (C, m, U) products out of memory (at 2500
      candidates and 1000 directions they would take 150 MB).
    """
    def block(idx):
        support = jnp.max(jnp.einsum("cmk,uk->cmu", table[idx], directions), axis=1)  # (B, U)
        return jnp.min(jnp.maximum(rest[None, :, :], support[:, None, :]), axis=-1)   # (B, J)
    return jax.lax.map(block, candidates.reshape(-1, _BOUND_BLOCK)).reshape(-1, rest.shape[0])


def candidate_bounds(table, grasp, facet_contacts, candidates, directions):
    """Upper bounds on candidate qualities.

    Args:
      table: (N, m, 6) wrenches (a JAX array); grasp: (n,) contacts; facet_contacts: (J,)
        positions in the grasp that may be replaced; candidates: (C,) candidate points;
      directions: (U, 6) unit directions.
    Returns:
      (C, J) bound on the quality of the grasp with grasp[facet_contacts[j]] replaced by
      candidates[c].
    """
    u = _jax.bucket(max(len(directions), 128))
    padded = np.resize(directions, (u, 6))  # repeated directions change no min or max
    own = np.max(np.asarray(table)[grasp] @ padded.T, axis=1)      # (n, U)
    rest = np.stack([np.max(np.delete(own, j, axis=0), axis=0) for j in facet_contacts])
    c = -(-len(candidates) // 512) * 512  # few shapes, little padding
    out = _jax.run(_bounds_kernel, table, jnp.asarray(np.resize(candidates, c)),
                   jnp.asarray(padded), jnp.asarray(rest))
    return np.asarray(out)[:len(candidates)]


def hull_optimize(table, grasp, first, max_iter, table_j=None):
    """One restart of Algorithm 2 with exact hulls.

    Args:
      table: (N, m, 6) primitive wrenches of every point.
      grasp: (n,) initial contacts.
      first: accept the first improving candidate (in bound order) instead of the best.
      max_iter: most swaps.
      table_j: the same table as a JAX array, when the caller holds one.
    Returns:
      (grasp (n,), history (k+1,) of qualities).
    """
    n_points, m, _ = table.shape
    table_j = jnp.asarray(table) if table_j is None else table_j
    grasp = np.array(grasp)
    quality = largest_ball(table[grasp].reshape(-1, 6))
    history = [quality]
    while quality > 0 and len(history) <= max_iter:
        current = hull(table[grasp].reshape(-1, 6))
        plane, facet_contacts = closest_facet(current, m)
        beyond = np.max(table @ plane[:6] + plane[6], axis=1) > CLASSIFY_TOL   # Ω_C
        beyond[grasp] = False
        candidates = np.flatnonzero(beyond)
        if len(candidates) == 0:
            break
        directions = _directions(table, grasp, facet_contacts, current)
        bounds = candidate_bounds(table_j, grasp, facet_contacts, candidates, directions)
        threshold = quality * (1 + IMPROVE_RTOL)
        best_q, best = threshold, None
        for flat in np.argsort(-bounds, axis=None, kind="stable"):
            c, col = divmod(int(flat), len(facet_contacts))
            if bounds[c, col] <= best_q:
                break                          # no remaining bound can win
            trial = grasp.copy()
            trial[facet_contacts[col]] = candidates[c]
            wrenches = table[trial].reshape(-1, 6)
            estimate = largest_ball_estimate(wrenches)  # most candidates lose: screen first
            if estimate is not None and estimate <= best_q * (1 - SCREEN_RTOL):
                continue
            q = largest_ball(wrenches)
            if q > best_q:
                best_q, best = q, trial
                if first:
                    break
        if best is None:
            break
        grasp, quality = best, best_q
        history.append(quality)
    return grasp, np.array(history)
