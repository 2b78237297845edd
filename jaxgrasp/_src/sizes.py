"""Block sizes and padding, in one place.

XLA compiles one executable per shape, so every kernel sees a few fixed shapes: batches are cut
into blocks of the sizes below and padded, and the padding never reaches a result. Each size says
what it keeps small; none changes a result.
"""

from __future__ import annotations

import numpy as np

# Restarts per kernel call (lax.map inside): one compiled shape serves every batch size.
RESTART_CHUNK = 16

# Points are padded with zero wrenches to a multiple of this: XLA's loops over points run several
# times slower over an odd count. A zero wrench is never a candidate or a completion.
POINT_ALIGN = 128

# Algorithm 1, cone classification: points per block, so that the (block, edges, facets)
# products against hundreds of facets never exist for all points at once.
CLASSIFY_BLOCK = 64

# Algorithm 1, cone classification: facets of cone(S) (spread over Qhull's list) in the screen
# that leaves the points that may be in C1 or C2 to the exact test against all of them (with
# four fingers Qhull's list has 150-340 rows, 60-136 facets once each; 32 left 1-20% of the
# knight's points). A cone of no more facets than this meets the exact test alone.
CONE_SCREEN_FACETS = 32

# ... and the least number of facets the exact test after that screen is compiled for (cone(S)
# padded by repetition). Each facet is once (hull.cone_facets): 60-136 on the YCB drill with four
# fingers, 57-115 on the knight, so two shapes (128, 256) rather than four (32 to 256), since each
# helper process compiles a shape the first time it meets one (the second of two identical W6
# calls took 1.0-1.3 s in Algorithm 1 against 0.36 s for the fourth).
CONE_FACETS_PADDED = 128

# The same for three fingers (cone(S) flat in H0, 50-70 facets), whose exact test is the
# costlier (pairs of each point's wrenches): the screen keeps 13% of the knight's points with 8,
# 11% with 16 (100 restarts on one core: 0.85, 0.75 s; 0.80 with 32).
FLAT_SCREEN_FACETS = 16

# Algorithm 1, cone classification: the points that pass the screen meet the exact test this
# many at a time (a multiple of CLASSIFY_BLOCK; one compiled shape whatever their number).
CLASSIFY_CALL = 512

# Passes over every wrench on the host (Algorithm 1's feasibility check): points per block, so
# that the (N, m, 6) table of all of them is never built (127 MB at 330k points and 8 cone
# edges; a block of 4,096 is 1.5 MB).
WRENCH_BLOCK = 1 << 12

# Algorithm 1's feasibility check: directions whose support points make the small LP tried first
# (32 sufficed on every mesh in data/, mu 0.1 to 1; 16 failed the box at mu 1, where the LP on
# every wrench then decides, in seconds at 330k points).
SUPPORT_DIRECTIONS = 32

# Algorithm 1, seven frictionless fingers: restarts x points of completion masks held at once.
MASK_BUDGET = 1 << 26

# Frictional Algorithm 2 bounds: the rows made exact at a time as the search reaches them
# (bound_loops has its own sizes, beside the loops they compile into). Then the directions of
# the first, cheap pass, the candidates whose deciding directions choose them, and, per
# replaceable contact, the directions of the NumPy prefilter before it (three fingers: the
# rests' ±u0 among them, which most candidates do not straddle).
BOUND_BLOCK = 128
BOUND_FIRST_PASS = 64
DECIDING_SAMPLE = 64
PREFILTER_DIRECTIONS = 4

# Frictional Algorithm 2, cutting planes: candidates whose cut bounds are computed in one product,
# and the facets (nearest the origin) that each losing candidate's hull adds as directions.
CUT_BLOCK = 128
CUTS_PER_HULL = 16
# ... and how many of the latest cut directions start the next iteration's cuts (16 to 128
# measured alike, on the YCB drill and the knight; each costs its support in every cut bound).
CARRIED_CUTS = 64
# ... and the polar walks a candidate gets before its hull is built, each from a region of the
# sphere not yet tried: on the walks recorded from W2 "first", "best" and W6, the first start's
# failures held 55, 125 and 98 losers; three more starts proved 52, 115 and 89 of them (the next
# three of least support, 32, 84 and 64), at about 0.02 ms a walk against a hull's 2.3 ms.
WALK_STARTS = 4

# Seven-finger Algorithm 2 on large objects: points per block of `swap_blocks` (each block's box
# decides whether its swaps are scored: 25-30 % of the 62,500-face knight's blocks of 32 are,
# 35-40 % of blocks of 64; 200 restarts took 1.57 s with blocks of 32, 2.2-2.4 with 16, 48 or
# 64), blocks scored per step (8: 1.77 s, 32: 1.59), and the points from which blocks are used
# (at 16k points, the YCB meshes, they were as often slower as faster than scoring every point;
# 4,750 points: 0.25-0.33 s against 0.16 for 200 restarts).
SWAP_BLOCK = 32
SWAP_GROUP = 16
SWAP_BLOCKS_FROM = 1 << 15

# Quality of 6-simplices: simplices per vectorised block (its [D | I] stays in cache) and per call.
SIMPLEX_BLOCK = 256
SIMPLEX_CALL = 1 << 13

# Quality of other grasps: grasps per call of the separating-direction kernel.
SEPARATION_CALL = 1 << 12


# Contact regions: the nearest points of each contact found in one k-d tree query for its margin;
# a region holding all of them is measured against every point.
MARGIN_NEIGHBOURS = 64

# Contact regions, the kernel's necessary condition: inequalities per zone (their mean, then the
# most spread out of the zone's own): each costs three products per point.
SCREEN_ROWS = 4

# Contact regions, host test of a zone's candidates: facets of each zone tried first (the most
# spread out), before the survivors meet all of them.
SPREAD_FACETS = 8


def bucket(n: int) -> int:
    """The next power of two >= n: batches of similar size share one compiled kernel."""
    return 1 << (max(int(n), 1) - 1).bit_length()  # (by np.log2: 6 us a call, against 1.2)


def pad_points(wrenches_t: np.ndarray) -> np.ndarray:
    """(6, N) wrenches padded with zero columns to a multiple of POINT_ALIGN. The kernels that
    take them keep the padding out of every result (a zero wrench is never a candidate)."""
    return np.pad(wrenches_t, ((0, 0), (0, -wrenches_t.shape[1] % POINT_ALIGN)))
