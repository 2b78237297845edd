"""Support functions of a few wrenches on many directions, compiled (numba), for frictional
Algorithm 2's host loop.

The support of a wrench set W on a unit direction u is h_W(u) = max_i u·w_i. Algorithm 2 asks
for it many times an iteration on small inputs: one candidate's m wrenches, or the grasp's
n m, on a few hundred directions. Written with NumPy, each such call is a dozen array calls
whose overhead is most of its time; written as loops over the six coordinates, it is one call.
Every number is a sum of six products in the order c = 0..5, so it may differ from a BLAS
product's in the last bit. Every use of them is a bound, with margins far above that
(BOUND_SLACK, CUT_RTOL): "best" takes the same swaps either way, and "first", which tries
candidates in the order of their bounds, may break a last-bit tie between two otherwise
(tests/test_kernels.py::test_rest_support_rounding_changes_no_best_swap).
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def _support(wrenches, direction):
    """max_i wrenches[i]·direction over (m, 6) wrenches."""
    top = -np.inf
    for i in range(wrenches.shape[0]):
        s = 0.0
        for c in range(6):
            s += wrenches[i, c] * direction[c]
        top = max(top, s)
    return top


@numba.njit(cache=True)
def least_support(candidate, directions, rest):
    """(value, index): the least over the (U, 6) directions of max(rest[u], h_c(u)), a trial's
    support when the candidate's (m, 6) wrenches replace a contact whose grasp without it has
    support rest (U,); the first index where several are least (as np.argmin). (inf, -1)
    when U is 0."""
    least, at = np.inf, -1
    for u in range(directions.shape[0]):
        value = max(rest[u], _support(candidate, directions[u]))
        if value < least:
            least, at = value, u
    return least, at


@numba.njit(cache=True)
def spread_starts(candidate, directions, rest, count, cos_max):
    """Up to `count` indices into the (U, 6) unit directions, in ascending order of the trial's
    support max(rest[u], h_c(u)) (ties to the lower index), each at an angle of more than
    arccos(cos_max) to every one before it: the least first (least_support's), then the least
    of each region of the sphere not yet tried, where the walk may find another local maximum
    of the polar."""
    values = np.empty(directions.shape[0])
    for u in range(directions.shape[0]):
        values[u] = max(rest[u], _support(candidate, directions[u]))
    chosen = np.empty(count, np.int64)
    found = 0
    for i in np.argsort(values, kind="mergesort"):  # stable: ties to the lower index
        apart = True
        for a in range(found):
            near = 0.0
            for c in range(6):
                near += directions[i, c] * directions[chosen[a], c]
            if near >= cos_max:
                apart = False
                break
        if apart:
            chosen[found] = i
            found += 1
            if found == count:
                break
    return chosen[:found]


@numba.njit(cache=True)
def rest_supports(own, directions, facet_contacts):
    """(J, U) rest_j(u): the support of the grasp's (n, m, 6) wrenches without contact
    facet_contacts[j], on (U, 6) directions (-inf for a grasp of one contact)."""
    n = own.shape[0]
    out = np.empty((len(facet_contacts), directions.shape[0]))
    support = np.empty(n)
    for u in range(directions.shape[0]):
        for k in range(n):
            support[k] = _support(own[k], directions[u])
        for j in range(len(facet_contacts)):
            top = -np.inf
            for k in range(n):
                if k != facet_contacts[j]:
                    top = max(top, support[k])
            out[j, u] = top
    return out


@numba.njit(cache=True)
def cut_bounds(wrenches, cols, directions, rest, start):
    """(B,) for each of B candidates, (m, 6) wrenches in (B, m, 6), replacing contact
    facet_contacts[cols[b]]: the least over the (K, 6) directions from `start` on of
    max(rest[cols[b], k], h_c(k)), rest (J, K) the rests' supports on them (inf where there
    are none)."""
    out = np.empty(wrenches.shape[0])
    for b in range(wrenches.shape[0]):
        low = np.inf
        for k in range(start, directions.shape[0]):
            r = rest[cols[b], k]
            if r < low:  # otherwise max(r, h) >= r >= low: no lower
                low = min(low, max(r, _support(wrenches[b], directions[k])))
        out[b] = low
    return out
