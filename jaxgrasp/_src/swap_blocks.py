"""Blocks of points that seven-finger Algorithm 2 can rule out before scoring their swaps.

Each iteration scores every point as a replacement for a vertex of F_Q (`alg2.swap_qualities`),
but few improve the grasp (on the 62,500-face knight a median 0.14 % of the points, a mean 5 %).
Here the points are grouped once per object into blocks of SWAP_BLOCK, by a k-d split of their
wrenches, each with an oriented box around them (the principal axes of its wrenches); each
iteration rules out, from the box alone, the blocks in which no swap can beat the current
quality, and scores only the others (a quarter to a third of them, on the knight). The blocks
scored are scored exactly as before, so the swaps taken are the same.

Why a block can be ruled out. With β(w) = A w + b the barycentric coordinates of w in the
current simplex (row 6 for F_Q), w replacing vertex j has new facet k at distance
φ_jk(t) = (b_k - b_j t) / |a_k - t a_j|, a function of t = β_k / β_j alone (`swap_qualities`'s
formula divided through by β_j > 0). φ_jk has one critical point, and is below the quality s
at t = b_k / b_j (where it is 0), so {t < b_k / b_j : φ_jk(t) > s} is a half-line t < τ_jk, τ_jk
the smaller root of (b_k - b_j t)^2 = s^2 |a_k - t a_j|^2. A block is ruled out when no point
in its box is beyond F_Q, or when for each j either no point has β_j > 0 or some k has
β_k >= τ_jk β_j over the whole box (interval arithmetic on the box): every swap there is then
not force closure or no better than s.

Margins: s^2 is the quality to beat less 1e-6 relative and τ is raised by 1e-7, both far above
the rounding of the scoring kernel (whose relative error would need a condition number near 1e9
to cross them), so a block ruled out never holds a swap that the scoring kernel would have taken.

The box test runs in float32 (0.14 -> 0.10 ms a call at 62,500 points; the scoring stays in
float64): each interval is widened by 32 u (|a_k| S + |b_k|), u = 2^-24 and S = |centre| + the
sum of the half-widths, which bounds the rounding of the float32 inputs and of the sums (at
most 9 u (|a_k||centre| + |b_k|) for the centre's value, 15 u |a_k| sum(half) for the reach,
3 u of their sum for the last addition), and τ is raised by 4 u (|τ| + 1) more, which covers
rounding τ and the products τ β_j to float32 (β_j > 0 is all that matters: no swap of j is
force closure elsewhere).
"""

from __future__ import annotations

import hashlib
import os
import typing

import jax
import jax.numpy as jnp
import numpy as np

from jaxgrasp._src import compilation
from jaxgrasp._src.sizes import SWAP_BLOCK, SWAP_GROUP
from jaxgrasp._src.stored import cached_arrays
from jaxgrasp._src.tolerances import CLASSIFY_TOL, TIE_RTOL


@compilation.traced_tree
class SwapBlocks(typing.NamedTuple):
    """The points of an object in blocks, with one extra block of zero wrenches that the
    kernel reads and writes for unused slots.

    Attributes:
      wrenches: (6, nb + 1, B) each block's wrenches (a block short of B repeats a point).
      index: (nb + 1, B) int, the point each slot holds (the extra block: N, no point).
      centre: (6, nb), axes: (6, 6, nb) (axis i, coordinate c), half: (6, nb): each block's box,
        centre + sum_i x_i axis_i with |x_i| <= half_i.
      box32: the box as the test reads it, in float32: the centre (6, nb), the axes scaled by
        their half-widths (6, 6, nb), and S = |centre| + sum_i half_i rounded up (nb,).
    """

    wrenches: jax.Array
    index: jax.Array
    centre: jax.Array
    axes: jax.Array
    half: jax.Array
    box32: tuple


def build(wrenches, size: int = SWAP_BLOCK) -> SwapBlocks:
    """SwapBlocks of (N, 6) wrenches (NumPy arrays; the caller moves them to the device).

    A k-d split: each node is split along the coordinate of its widest spread, at a multiple of
    `size` points, level by level (one sort for all nodes of a level: the key is the node, plus
    the coordinate scaled into [0, 0.5] of its node's range)."""
    w = np.asarray(wrenches, dtype=np.float64)
    n = len(w)
    order, starts = np.arange(n), np.array([0, n])
    while np.max(np.diff(starts)) > size:
        lengths = np.diff(starts)
        node = np.repeat(np.arange(len(lengths)), lengths)
        sorted_w = w[order]
        low = np.minimum.reduceat(sorted_w, starts[:-1])
        spread = np.maximum.reduceat(sorted_w, starts[:-1]) - low
        axis = np.argmax(spread, axis=1)
        rows = np.arange(len(lengths))
        coordinate = sorted_w[np.arange(n), axis[node]] - low[rows, axis][node]
        width = spread[rows, axis][node]
        key = node + 0.5 * coordinate / np.where(width > 0, width, 1.0)
        order = order[np.argsort(key, kind="stable")]
        half = np.where(lengths > 2 * size, -(-(lengths // 2) // size) * size, lengths // 2)
        starts = np.union1d(starts, (starts[:-1] + half)[lengths > size])
    lengths = np.diff(starts)
    nb = len(lengths)
    slot = np.minimum(np.arange(size)[None, :], lengths[:, None] - 1)  # short blocks repeat
    index = np.full((nb + 1, size), n, np.int64)
    index[:nb] = order[starts[:-1, None] + slot]
    points = w[index[:nb]]  # (nb, B, 6)
    mean = points.mean(axis=1)
    centred = points - mean[:, None]
    # principal axes (rows), from each block's 6x6 scatter matrix; any orthonormal axes would
    # do (the box is measured along them), these make it tight
    axes = np.swapaxes(np.linalg.eigh(np.einsum("bpi,bpj->bij", centred, centred))[1], 1, 2)
    proj = np.einsum("bpc,bic->bpi", centred, axes)
    low, high = proj.min(axis=1), proj.max(axis=1)
    centre = mean + np.einsum("bi,bic->bc", (low + high) / 2, axes)
    # a little wider than the points, for the rounding of the projections
    half = (high - low) / 2 * (1 + 1e-9) + 1e-12 * np.max(np.abs(w), initial=1.0)
    return _with_box32(
        _blocked(w, index),
        index,
        centre.T.copy(),
        np.transpose(axes, (1, 2, 0)).copy(),
        half.T.copy(),
    )


def _with_box32(wrenches, index, centre, axes, half):
    size = (np.linalg.norm(centre, axis=0) + half.sum(axis=0)) * (1 + 1e-6)
    box32 = (centre, axes * half[:, None, :], size)
    return SwapBlocks(
        wrenches, index, centre, axes, half, tuple(x.astype(np.float32) for x in box32)
    )


def _blocked(w, index):
    """(6, nb + 1, B) the wrenches of each slot of index (nb + 1, B); the extra block zero."""
    blocked = np.zeros((6,) + index.shape)
    blocked[:, :-1] = np.moveaxis(w[index[:-1]], 2, 0)
    return blocked


_VERSION = b"swap-blocks-1"  # part of the cache key: bump it when build() changes


def cached_build(wrenches, folder, size: int = SWAP_BLOCK) -> SwapBlocks:
    """build(wrenches, size), kept in folder/blocks/ under a hash of the wrenches: a new process
    on the same object loads it (building takes 0.1 s at 62,500 points, 0.7 s at 330,001)."""
    w = np.ascontiguousarray(wrenches, dtype=np.float64)
    key = hashlib.sha256(_VERSION + str(size).encode() + w.tobytes()).hexdigest()[:32]
    kept = ("index", "centre", "axes", "half")  # the wrenches are the table's own rows

    def make():
        blocks = build(w, size)
        return {name: getattr(blocks, name) for name in kept}

    saved = cached_arrays(os.path.join(folder, "blocks", f"{key}.npz"), make)
    return _with_box32(_blocked(w, saved["index"]), *(saved[name] for name in kept))


def _thresholds(a, b, floor):
    """(6, 7) τ_jk (raised by its margin) and whether it rules anything out: a_j, b_j for the
    replaceable vertices j < 6, every facet k (k = 6: F_Q's)."""
    s2 = floor * (1 - 1e-6)
    g = jnp.sum(a * a, axis=1)
    gram = a @ a.T
    bj, bk = b[:6, None], b[None, :]
    # (b_k - b_j t)^2 - s^2 |a_k - t a_j|^2 = A t^2 - 2 B t + C
    quad = bj * bj - s2 * g[:6, None]
    lin = bk * bj - s2 * gram[:6, :]
    const = bk * bk - s2 * g[None, :]
    disc = lin * lin - quad * const
    root = jnp.sqrt(jnp.maximum(disc, 0.0))
    # the smaller root, without cancellation
    tau = jnp.where(
        lin > 0,
        const / jnp.where(lin + root != 0, lin + root, 1.0),
        (lin - root) / jnp.where(quad > 0, quad, 1.0),
    )
    # A <= 0 (facet j about as near as F_Q): the set is not a half-line; that j is kept
    usable = (quad > 0) & (disc > 0) & ~jnp.eye(6, 7, dtype=bool)
    return jnp.where(usable, tau + 1e-7 * (jnp.abs(tau) + 1.0), 0.0), usable


_EPS32 = 2.0**-24  # float32's unit roundoff


def intervals(a, b, blocks: SwapBlocks):
    """([7] low, [7] high): (nb,) float32 bounds of β_k = a_k·x + b_k over each block's box,
    widened for the rounding of their float32 computation (see the module's docstring)."""
    centre, scaled, size = blocks.box32
    norms = jnp.sqrt(jnp.sum(a * a, axis=1))
    slack = 32 * _EPS32 * (norms[:, None] * size[None, :] + jnp.abs(b)[:, None])
    a, b, slack = a.astype(jnp.float32), b.astype(jnp.float32), slack.astype(jnp.float32)
    low, high = [], []
    for k in range(7):  # unrolled: one loop over blocks
        mid = sum(a[k, c] * centre[c] for c in range(6)) + b[k]
        reach = sum(jnp.abs(sum(a[k, c] * scaled[i, c] for c in range(6))) for i in range(6))
        reach = reach + slack[k]
        low.append(mid - reach)
        high.append(mid + reach)
    return low, high


def live(a, b, floor, blocks: SwapBlocks):
    """(nb,) bool: the blocks that may hold a swap of squared quality above floor.

    Args: a (7, 6), b (7,) the current simplex's rows, ordered as in swap_qualities (row 6:
    F_Q); floor: the squared quality a swap must beat; blocks: SwapBlocks.
    """
    tau, usable = _thresholds(a, b, floor)
    tau = (tau + 4 * _EPS32 * (jnp.abs(tau) + 1.0)).astype(jnp.float32)
    low, high = intervals(a, b, blocks)
    some = jnp.zeros(blocks.centre.shape[1], bool)
    for j in range(6):
        kept = high[j] > 0.5 * CLASSIFY_TOL
        for k in range(7):
            if k != j:  # β_k >= τ β_j for every β_j of the box
                t = tau[j, k]
                kept &= ~(usable[j, k] & (low[k] >= jnp.maximum(t * high[j], t * low[j])))
        some |= kept
    return some & (low[6] < -0.5 * CLASSIFY_TOL)


def tie_rule(values, points, floor, first, none):
    """The swap Algorithm 2 takes among scored points: the lowest point index among the squared
    qualities above floor and, unless first, within 2 TIE_RTOL of the largest; `none` where
    none is above floor. values, points: (P,) (any shape); first: a Python bool."""
    band = 0.0 if first else jnp.max(values) * (1 - 2 * TIE_RTOL)
    tied = (values > floor) & (values >= band)
    return jnp.min(jnp.where(tied, points, none))


def block_choice(score, a, b, floor, blocks: SwapBlocks, first, none):
    """tie_rule over every point, from the live blocks alone (a block ruled out holds no swap
    above floor): the point Algorithm 2 swaps in, or `none`.

    score: swap_qualities' first output for (6, P) columns; first: a Python bool."""
    return _choice(score, a, b, floor, blocks, live(a, b, floor, blocks), first, none)


def _choice(score, a, b, floor, blocks, mask, first, none):
    """block_choice for the blocks of `mask` (nb,), scored SWAP_GROUP at a time, in order,
    without a buffer of every point's score (zeroing it, scattering into it and reducing it
    took 15-20 % of "first"'s iterations at 62,500 points, one core).

    "first" keeps the lowest point above floor. "best" keeps the largest score so far and the
    lowest point that the rule of each group reaching it picks (such a group's band is the
    band; exact ties across groups are common, see alg2.swap_qualities). A group whose largest
    is within the band but below the largest applied a lower band of its own: then (rare: no
    iteration of 836 on the original knight) the live blocks are scored again into a buffer
    of every point, 0 in the blocks ruled out, and tie_rule decides."""
    nb, size = blocks.index.shape[0] - 1, blocks.index.shape[1]
    # the live blocks first, in order; then the extra block, whose slots are never FC
    position = jnp.where(mask, jnp.cumsum(mask) - 1, nb + SWAP_GROUP)
    ids = jnp.full(nb + SWAP_GROUP, nb).at[position].set(jnp.arange(nb), mode="drop")
    groups = (jnp.sum(mask) + SWAP_GROUP - 1) // SWAP_GROUP

    def group(i):
        chosen = jax.lax.dynamic_slice_in_dim(ids, i * SWAP_GROUP, SWAP_GROUP)
        return chosen, score(a, b, blocks.wrenches[:, chosen, :].reshape(6, -1))

    if first:

        def lowest(i, point):
            chosen, values = group(i)
            points = blocks.index[chosen].reshape(-1)
            return jnp.minimum(point, tie_rule(values, points, floor, True, none))

        return jax.lax.fori_loop(0, groups, lowest, jnp.asarray(none, blocks.index.dtype))

    def streamed(i, carry):
        top, point, near = carry
        chosen, values = group(i)
        high = jnp.max(values)
        mine = tie_rule(values, blocks.index[chosen].reshape(-1), floor, False, none)
        above, same = high > top, high == top
        # a group within the band of the largest but not at it: its own rule used a lower band
        near = jnp.where(above, top >= high * (1 - 2 * TIE_RTOL), near)
        near |= ~above & ~same & (high >= top * (1 - 2 * TIE_RTOL)) & (high > floor)
        point = jnp.where(above, mine, jnp.where(same, jnp.minimum(point, mine), point))
        return jnp.maximum(top, high), point, near

    init = (
        jnp.zeros((), blocks.wrenches.dtype),
        jnp.asarray(none, blocks.index.dtype),
        jnp.asarray(False),
    )
    top, point, near = jax.lax.fori_loop(0, groups, streamed, init)

    def everywhere(_):
        def scattered(i, out):
            chosen, values = group(i)
            return out.at[chosen].set(values.reshape(SWAP_GROUP, size))

        out = jax.lax.fori_loop(
            0, groups, scattered, jnp.zeros((nb + 1, size), blocks.wrenches.dtype)
        )
        return tie_rule(out, blocks.index, floor, False, none)

    return jax.lax.cond(near & (top > floor), everywhere, lambda _: point, None)
