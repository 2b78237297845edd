"""The hot kernels of Algorithm 2 against plain NumPy/SciPy on the knight.

Frictionless: `alg2.swap_qualities` (every swap of a simplex at once) against a Qhull hull of each
swapped simplex, and `swap_blocks` (the blocks of points whose swaps need not be scored) against
every swapped simplex's own inverse and against the kernel on every point. Frictional:
`alg2_hull.candidate_bounds` against the support-function bound computed directly, and against
Qhull (a bound must never be below the quality), `alg2_hull.in_bound_order` against NumPy's
stable argsort, and Algorithm 2 with and without the cut directions carried between iterations.
"""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from reference import ref_quality

import jaxgrasp as jg
from jaxgrasp._src import alg2, alg2_hull, bound_loops, polygon_facets, swap_blocks
from jaxgrasp._src.contact import object_wrenches
from jaxgrasp._src.hull import closest_facet, hull
from jaxgrasp._src.quality import simplex_facets
from jaxgrasp._src.sizes import DECIDING_SAMPLE
from jaxgrasp._src.tolerances import CLASSIFY_TOL, IMPROVE_RTOL, TIE_RTOL


def test_swap_qualities_match_qhull_of_each_swap(knight):
    """For each candidate, the kernel's quality is the best over its six swaps of F_Q's vertices,
    each swapped simplex's quality from its own Qhull hull; at most one swap is FC, and the
    kernel names it."""
    model = jg.ContactModel(7)
    w = object_wrenches(knight, model)[:, 0, :]
    grasps = jg.find_fc_grasps(knight, model, restarts=3, seed=2).grasps
    rng = np.random.default_rng(0)
    checked = fc_swaps = 0
    with jax.enable_x64(True):
        for grasp in grasps:
            a, b, _ = simplex_facets(jnp.asarray(w[grasp]))
            q_idx = int(np.argmin(b / np.linalg.norm(a, axis=1)))
            order = np.append(np.arange(6) + (np.arange(6) >= q_idx), q_idx)
            a, b = a[order], b[order]
            q2, vertex = jax.jit(alg2.swap_qualities)(a, b, jnp.asarray(w.T))
            q2, vertex = np.asarray(q2), np.asarray(vertex)
            beyond = np.flatnonzero(np.asarray(a[6]) @ w.T + float(b[6]) < -CLASSIFY_TOL)
            sample = np.concatenate(
                [rng.choice(beyond, 120, replace=False), rng.choice(len(w), 40, replace=False)]
            )
            for p in sample:
                per_vertex = []
                for j in range(6):
                    swapped = grasp[order].copy()
                    swapped[j] = p
                    per_vertex.append(ref_quality(w[swapped]))
                per_vertex = np.array(per_vertex)
                assert np.sum(per_vertex > 0) <= 1
                expected = per_vertex.max() if p in beyond else 0.0
                np.testing.assert_allclose(np.sqrt(q2[p]), expected, rtol=1e-9, atol=1e-12)
                if expected > 0:
                    assert vertex[p] == np.argmax(per_vertex)
                    fc_swaps += 1
                checked += 1
    assert checked == 3 * 160 and fc_swaps > 100


def test_swap_blocks_hold_every_point_inside_their_boxes(knight):
    """Each point is in a block (short blocks repeat one of theirs), inside that block's box."""
    w = object_wrenches(knight, jg.ContactModel(7))[:, 0, :]
    blocks = swap_blocks.build(w, 32)
    index = blocks.index[:-1]
    assert np.array_equal(np.unique(index), np.arange(len(w)))
    assert np.all(blocks.index[-1] == len(w)) and not blocks.wrenches[:, -1].any()
    np.testing.assert_array_equal(np.moveaxis(blocks.wrenches[:, :-1], 0, 2), w[index])
    axes = np.transpose(blocks.axes, (2, 0, 1))  # (nb, axis, coordinate)
    np.testing.assert_allclose(
        axes @ np.swapaxes(axes, 1, 2), np.broadcast_to(np.eye(6), axes.shape), atol=1e-12
    )
    offsets = np.einsum("bpc,bic->bpi", w[index] - blocks.centre.T[:, None], axes)
    assert np.all(np.abs(offsets) <= blocks.half.T[:, None, :])


def test_swap_block_intervals_hold_every_points_beta(knight):
    """The float32 box test's bounds of β_k = a_k·w + b_k hold every point of the block, by
    float64 NumPy, for simplices from Algorithm 1's grasps to local optima. The points of the
    original knight sit 30 to 60 units from the wrench origin, more than the box sizes: the
    rounding margin matters there."""
    w = object_wrenches(knight, jg.ContactModel(7))[:, 0, :]
    for points in (w, w + np.array([40.0, -30.0, 20.0, 0.0, 10.0, -50.0])):
        blocks = swap_blocks.build(points, 32)
        index = blocks.index[:-1]
        beyond = 0
        for grasp in _simplex_states(knight):
            m = np.vstack([points[grasp].T, np.ones(7)])
            inv = np.linalg.inv(m)
            a, b = inv[:, :6], inv[:, 6]
            beta = points[index] @ a.T + b  # (nb, B, 7)
            with jax.enable_x64(True):  # as inside Algorithm 2
                low, high = swap_blocks.intervals(jnp.asarray(a), jnp.asarray(b), blocks)
            low, high = np.stack(low, axis=-1), np.stack(high, axis=-1)  # (nb, 7)
            assert low.dtype == np.float32
            assert np.all(beta >= low[:, None, :].astype(np.float64))
            assert np.all(beta <= high[:, None, :].astype(np.float64))
            # and the whole box: its exact interval, in float64 (points seldom reach a corner)
            mid = a @ blocks.centre + b[:, None]  # (7, nb)
            reach = np.sum(np.abs(np.einsum("kc,icb->kib", a, blocks.axes)) * blocks.half, axis=1)
            rounding = 1e-12 * (np.abs(mid) + reach)
            assert np.all(low.T <= mid - reach + rounding) and np.all(
                high.T >= mid + reach - rounding
            )
            beyond += int(np.sum(low[:, 6] < 0))
        assert beyond > 0


def test_swap_blocks_kept_on_disk_are_the_blocks_built(knight, tmp_path):
    """cached_build writes the blocks once and loads the same arrays after; a damaged file (not
    an npz, or a zip cut short) is built again, and replaced."""
    w = object_wrenches(knight, jg.ContactModel(7))[:, 0, :]
    built = swap_blocks.build(w, 32)
    results = [swap_blocks.cached_build(w, tmp_path, 32)]
    (path,) = (tmp_path / "blocks").iterdir()
    whole = path.read_bytes()
    results.append(swap_blocks.cached_build(w, tmp_path, 32))
    for damage in (b"not an npz", whole[: len(whole) // 2]):
        path.write_bytes(damage)
        results.append(swap_blocks.cached_build(w, tmp_path, 32))
        with np.load(path) as saved:  # replaced by a whole file
            np.testing.assert_array_equal(saved["index"], built.index)
    for blocks in results:
        for mine, theirs in zip(jax.tree.leaves(blocks), jax.tree.leaves(built), strict=True):
            np.testing.assert_array_equal(mine, theirs)


def _simplex_states(obj, restarts=4):
    """Grasps of seven frictionless fingers from Algorithm 1's FC grasps to Algorithm 2's local
    optima: the first, after 1 and 4 swaps, and the last."""
    model = jg.ContactModel(7)
    start = jg.find_fc_grasps(obj, model, restarts=restarts, seed=5).grasps
    steps = [jg.optimize(obj, model, start, max_iter=k).grasps for k in (1, 4, 200)]
    return np.concatenate([start] + steps)


def _reference_swaps(w, vertices, points):
    """(P,) the best largest-ball radius over the six swaps of vertices[:6] by each point, from
    each swapped simplex's own 7x7 inverse (0 where none is force closure)."""
    swapped = np.repeat(vertices[None, None], len(points), axis=0).repeat(6, axis=1)
    swapped[:, np.arange(6), np.arange(6)] = w[points][:, None]  # (P, 6 swaps, 7, 6)
    m = np.concatenate([np.swapaxes(swapped, 2, 3), np.ones(swapped.shape[:2] + (1, 7))], axis=2)
    flat = np.abs(np.linalg.det(m)) < 1e-12  # (a grasp's own point): no simplex, radius 0
    inv = np.linalg.inv(np.where(flat[..., None, None], np.eye(7), m))
    a, b = inv[..., :6], inv[..., 6]
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.min(b / np.linalg.norm(a, axis=-1), axis=-1)
    return np.max(np.where(np.all(b > 0, axis=-1) & ~flat, q, 0.0), axis=1)


def _tie_rule(values, points, floor, first, none):
    """Algorithm 2's rule in NumPy: the lowest point among the values above floor and, unless
    first, within 2 TIE_RTOL of the largest (0 counting as a value: the blocks ruled out)."""
    band = 0.0 if first else max(np.max(values), 0.0) * (1 - 2 * TIE_RTOL)
    tied = (values > floor) & (values >= band)
    return int(np.min(points[tied])) if tied.any() else none


def test_swap_blocks_ruled_out_hold_no_improving_swap(knight):
    """A block ruled out holds no swap that beats the quality asked for: by every swapped
    simplex's own inverse, and by the scoring kernel over all the points; and the swap the
    blocks pick, both strategies, is the one the rule picks over every point's score (so
    Algorithm 2 takes the same swaps). Besides each grasp's own quality, higher ones (quantiles
    of its swaps' qualities) put many swaps near the line."""
    w = object_wrenches(knight, jg.ContactModel(7))[:, 0, :]
    blocks = swap_blocks.build(w, 32)
    index = blocks.index[:-1].ravel()
    ruled_out = near = 0
    with jax.enable_x64(True):
        device = jax.tree_util.tree_map(jnp.asarray, blocks)
        score = jax.jit(lambda a, b, cols: alg2.swap_qualities(a, b, cols)[0])
        live = jax.jit(swap_blocks.live)
        chosen = {
            first: jax.jit(
                lambda a, b, f, bl, first=first: swap_blocks.block_choice(
                    lambda a, b, c: alg2.swap_qualities(a, b, c)[0], a, b, f, bl, first, len(w)
                )
            )
            for first in (True, False)
        }
        for grasp in _simplex_states(knight):
            a, b, _ = simplex_facets(jnp.asarray(w[grasp]))
            dist = np.asarray(b) / np.linalg.norm(np.asarray(a), axis=1)
            q_idx = int(np.argmin(dist))
            order = np.append(np.arange(6) + (np.arange(6) >= q_idx), q_idx)
            a, b = a[order], b[order]
            everywhere = np.asarray(score(a, b, jnp.asarray(w.T)))[index]
            reference = _reference_swaps(w, w[grasp][order], index)
            quality = dist[q_idx] * (1 + IMPROVE_RTOL)
            swaps = reference[reference > quality]
            for radius in [quality] + list(
                np.quantile(swaps, [0.5, 0.9, 0.99]) if len(swaps) else []
            ):
                floor = radius**2
                mask = np.repeat(np.asarray(live(a, b, floor, device)), 32)
                ruled_out += int(np.sum(~mask)) // 32
                assert not np.any((everywhere > floor) & ~mask)
                assert np.all(mask[reference > radius * (1 + 1e-9)])
                near += int(np.sum((reference > radius) & (reference < radius * 1.01)))
                for first in (True, False):  # the point the blocks pick: every point's rule
                    expected = _tie_rule(everywhere, index, floor, first, len(w))
                    assert int(chosen[first](a, b, floor, device)) == expected
    assert near > 100 and ruled_out > 0


@pytest.mark.parametrize("first", [True, False])
def test_block_choice_is_the_rule_over_every_point_with_ties_across_groups(first):
    """The blocks' choice (groups of SWAP_GROUP blocks, scored one group after another) is the
    rule over all the points, also with exact ties and ties within the band but not exact in
    different groups (which send "best" to its second pass), and with nothing above floor.
    The scores are the wrenches' first coordinate, planted."""
    rng = np.random.default_rng(11)
    n = 32 * 80  # 80 blocks: 5 groups
    w = rng.normal(size=(n, 6))
    top = 3.0
    cases = {
        "exact ties": [top, top, top],
        "ties within the band": [top, top * (1 - 1.5 * TIE_RTOL), top * (1 - 0.5 * TIE_RTOL)],
        "just outside the band": [top, top * (1 - 3 * TIE_RTOL)],
        "one best": [top],
    }
    checked = 0
    with jax.enable_x64(True):
        for planted in cases.values():
            x = rng.uniform(0.0, 2.0, n)
            spots = rng.choice(n, len(planted), replace=False)
            x[spots] = planted
            w[:, 0] = x
            blocks = swap_blocks.build(w, 32)
            groups = len({int(np.flatnonzero((blocks.index == p).any(1))[0]) // 16 for p in spots})
            device = jax.tree_util.tree_map(jnp.asarray, blocks)
            nb = blocks.index.shape[0] - 1
            for mask in (np.ones(nb, bool), rng.random(nb) < 0.6):
                live = np.repeat(mask, 32)
                values = np.where(live, blocks.wrenches[0, :-1].ravel(), 0.0)
                for floor in (1.0, 2.5, 4.0):
                    got = swap_blocks._choice(
                        lambda a, b, c: c[0],
                        None,
                        None,
                        floor,
                        device,
                        jnp.asarray(mask),
                        first,
                        n,
                    )
                    index = blocks.index[:-1].ravel()
                    assert int(got) == _tie_rule(values, index, floor, first, n)
                    checked += 1
            assert groups > 1 or len(planted) == 1  # the planted points span groups
    assert checked == 24


def test_swap_block_thresholds_are_where_a_facet_reaches_the_quality(knight):
    """τ_jk, before its margin, is where the distance of facet k after swapping vertex j,
    φ(t) = (b_k - b_j t) / |a_k - t a_j| with t = β_k / β_j, falls to the quality asked for:
    above it just below τ, at or under it from τ (with the margin) on."""
    w = object_wrenches(knight, jg.ContactModel(7))[:, 0, :]
    checked = 0
    with jax.enable_x64(True):
        for grasp in _simplex_states(knight, restarts=2):
            a, b, _ = simplex_facets(jnp.asarray(w[grasp]))
            a, b = np.asarray(a), np.asarray(b)
            dist = b / np.linalg.norm(a, axis=1)
            q = np.argmin(dist)
            order = np.append(np.arange(6) + (np.arange(6) >= q), q)
            a, b = a[order], b[order]
            s = dist[q] * 1.05  # a quality above the grasp's own: some pairs usable
            tau, usable = map(
                np.asarray, swap_blocks._thresholds(a, b, (s / (1 - 1e-6) ** 0.5) ** 2)
            )
            for j, k in zip(*np.nonzero(usable)):

                def phi(t):
                    return (b[k] - b[j] * t) / np.linalg.norm(a[k] - t * a[j])

                step = 1e-7 * (abs(tau[j, k]) + 1.0)
                assert phi(tau[j, k]) <= s * (1 + 1e-12)
                assert phi(tau[j, k] - 3 * step) > s
                checked += 1
    assert checked > 50


@pytest.mark.parametrize("strategy", ["best", "first"])
def test_swap_blocks_leave_algorithm_2_unchanged(knight, box, strategy, monkeypatch):
    """Seven frictionless fingers with blocks (forced below their usual size) take the same swaps
    as scoring every point: the same grasps, iterations and quality histories, bit for bit."""
    model = jg.ContactModel(7)
    for obj in (knight, box):
        grasps = jg.find_fc_grasps(obj, model, restarts=12, seed=3).grasps
        monkeypatch.setattr(alg2, "SWAP_BLOCKS_FROM", 1 << 40)
        plain = jg.optimize(obj, model, grasps, strategy=strategy)
        monkeypatch.setattr(alg2, "SWAP_BLOCKS_FROM", 0)
        blocked = jg.optimize(obj, model, grasps, strategy=strategy)
        assert plain.iterations.sum() > 12
        np.testing.assert_array_equal(blocked.grasps, plain.grasps)
        np.testing.assert_array_equal(blocked.history, plain.history)
        np.testing.assert_array_equal(blocked.quality, plain.quality)


@pytest.mark.parametrize("blocks_from", [1 << 40, 0])
def test_optimize_reports_the_qualities_jg_quality_gives(knight, blocks_from, monkeypatch):
    """Seven fingers' Algorithm 2 iterates on qualities from a 7x7 inverse, but reports jg.quality's
    initial and final ones, bit for bit: for grasps it improves, a grasp it cannot improve, a
    grasp that is not force closure and a -1 row; with and without swap blocks."""
    model = jg.ContactModel(7)
    monkeypatch.setattr(alg2, "SWAP_BLOCKS_FROM", blocks_from)
    grasps = jg.find_fc_grasps(knight, model, restarts=16, seed=5).grasps
    optimum = jg.optimize(knight, model, grasps[:1]).grasps  # no swap improves it
    not_fc = np.arange(7) * (knight.n_points // 7)  # seven scattered points: not FC here
    assert not jg.is_force_closure(knight, model, not_fc)
    given = np.vstack([grasps, optimum, not_fc, -np.ones(7, int)])
    opt = jg.optimize(knight, model, given)
    live = given[:, 0] >= 0
    assert opt.iterations.sum() > 16 and opt.iterations[16] == 0
    np.testing.assert_array_equal(opt.quality[live], jg.quality(knight, model, opt.grasps[live]))
    np.testing.assert_array_equal(opt.initial_quality[live], jg.quality(knight, model, given[live]))
    np.testing.assert_array_equal(opt.quality[~live], 0.0)
    assert opt.quality[17] == 0.0 and opt.quality[16] == opt.initial_quality[16] > 0


def _support_bound(own, candidate_wrenches, facet_contacts, directions):
    """min over u of max(support of the grasp without contact j, support of the candidate)."""
    h_own = np.max(np.einsum("nmk,uk->nmu", own, directions), axis=1)
    rest = np.stack([np.max(np.delete(h_own, j, axis=0), axis=0) for j in facet_contacts])
    h_c = np.max(np.einsum("cmk,uk->cmu", candidate_wrenches, directions), axis=1)
    return np.min(np.maximum(rest[None], h_c[:, None]), axis=-1)


@pytest.mark.parametrize("fingers,mu", [(4, 0.2), (3, 0.5)])
def test_candidate_bounds_exact_above_threshold_and_never_below_quality(
    knight, fingers, mu, monkeypatch
):
    model = jg.ContactModel(fingers, mu=mu, cone_edges=8)
    table = object_wrenches(knight, model)
    grasps = jg.find_fc_grasps(knight, model, restarts=2, seed=3).grasps
    rng = np.random.default_rng(1)
    narrowed = 0
    with jax.enable_x64(True):
        tables = alg2_hull.bound_tables(table)
        for grasp in grasps:
            current = hull(table[grasp].reshape(-1, 6))
            quality = -np.max(current.equations[:, -1])
            plane, facet_contacts = closest_facet(current, model.cone_edges)
            beyond = np.max(table @ plane[:6] + plane[6], axis=1) > CLASSIFY_TOL
            beyond[grasp] = False
            candidates = np.flatnonzero(beyond)
            directions = alg2_hull._directions(table, grasp, facet_contacts, current)
            full = _support_bound(table[grasp], table[candidates], facet_contacts, directions)
            for threshold in (quality, 1.3 * quality):
                rows, ceilings, exact, tighter = alg2_hull.candidate_bounds(
                    tables,
                    table[grasp],
                    candidates,
                    table[candidates],
                    facet_contacts,
                    directions,
                    threshold,
                )
                above = np.max(full, axis=1) > threshold
                assert above.sum() > 10 and set(np.flatnonzero(above)) <= set(rows.tolist())
                # every candidate left out is at or below threshold; the ceilings are above
                left_out = np.setdiff1d(np.arange(len(candidates)), rows)
                assert np.all(full[left_out] <= threshold * (1 + 1e-12))
                assert np.all(ceilings >= full[rows] - 1e-12)
                np.testing.assert_allclose(exact(rows), full[rows], rtol=1e-12, atol=1e-15)
                # closer ceilings (four fingers): still above the exact bounds, within the margin
                assert (tighter is None) == (fingers == 3)
                if tighter is not None:
                    block = rows[np.argsort(-np.max(ceilings, axis=1), kind="stable")[:40]]
                    closer = tighter(block)
                    assert np.all(closer >= full[block] - 1e-12)
                    assert np.all(closer <= full[block] + 2 * tables.margin)
                    np.testing.assert_array_equal(tighter(block), closer)  # kept: the same
                    np.testing.assert_allclose(exact(block), full[block], rtol=1e-12, atol=1e-15)
                # Blocks as in_bound_order makes them exact (highest ceilings first), each over
                # the directions its own ceilings need: the lower the block, the fewer.
                by_ceiling = rows[np.argsort(-np.max(ceilings, axis=1), kind="stable")]
                used = []
                kernel = alg2_hull._exact_bounds
                with monkeypatch.context() as m:
                    m.setattr(
                        alg2_hull,
                        "_exact_bounds",
                        lambda t, c, d, *a, **k: used.append(len(d)) or kernel(t, c, d, *a, **k),
                    )
                    for block in (by_ceiling[:16], by_ceiling[-16:], by_ceiling[::5]):
                        np.testing.assert_allclose(
                            exact(block), full[block], rtol=1e-12, atol=1e-15
                        )
                if np.isfinite(ceilings).all():  # a first pass gave them (else: every one)
                    assert used[1] < used[0] <= len(directions)
                    narrowed += 1
            # A valid bound: no candidate's quality is above it (the highest bounds, which the
            # optimiser tries, and some at random).
            flat = np.concatenate(
                [np.argsort(-full, axis=None)[:30], rng.integers(0, full.size, 20)]
            )
            qualities = []
            for c, col in zip(*np.unravel_index(flat, full.shape)):
                trial = grasp.copy()
                trial[facet_contacts[col]] = candidates[c]
                qualities.append(ref_quality(table[trial].reshape(-1, 6)))
                assert qualities[-1] <= max(full[c, col], 0.0) * (1 + 1e-12)
            assert np.count_nonzero(qualities) >= 3
    assert narrowed >= 2


def _first_iteration(obj, fingers, mu, seed):
    """What frictional Algorithm 2's first iteration from one initial grasp works with: the
    wrench table, its BoundTables, the grasp, F_Q's plane and contacts, the bound directions
    and their rest supports."""
    model = jg.ContactModel(fingers, mu=mu, cone_edges=8)
    with jax.enable_x64(True):
        table = object_wrenches(obj, model)
        tables = alg2_hull.bound_tables(table)
        grasp = jg.find_fc_grasps(obj, model, restarts=1, seed=seed).grasps[0]
        current = hull(table[grasp].reshape(-1, 6))
        plane, facet_contacts = closest_facet(current, model.cone_edges)
        directions = alg2_hull._directions(table, grasp, facet_contacts, current)
        rest = alg2_hull._rest_support(table[grasp], directions, facet_contacts)
    return table, tables, grasp, plane, facet_contacts, directions, rest


@pytest.mark.parametrize("fingers,mu", [(4, 0.2), (3, 0.5)])
def test_deciding_directions_are_where_the_samples_bounds_are_reached(knight, fingers, mu):
    """The float32 loop's argmins: for each sampled candidate and column, a direction where
    max(rest_j(u), h_c(u)) is the minimum over all directions, to float32 rounding (a NumPy
    float64 reference); the directions chosen are the most frequent of them."""
    table, tables, grasp, plane, facet_contacts, directions, rest = _first_iteration(
        knight, fingers, mu, seed=5
    )
    with jax.enable_x64(True):
        candidates = np.flatnonzero(np.max(table @ plane[:6] + plane[6], axis=1) > CLASSIFY_TOL)
        candidates = np.setdiff1d(candidates, grasp)
        rows = np.arange(len(candidates))
        count = 16
        order = np.argsort(np.min(rest, axis=0), kind="stable")  # as candidate_bounds has it
        chosen = alg2_hull._deciding_directions(
            tables, candidates, rows, directions, rest, count, order
        )
    pick = candidates[rows[np.linspace(0, len(rows) - 1, DECIDING_SAMPLE).astype(np.int64)]]
    h_c = np.max(np.einsum("smk,uk->smu", table[pick], directions), axis=1)
    values = np.maximum(rest[None], h_c[:, None])  # (S, J, U) in float64
    ordered = np.sort(values, axis=-1)
    tol = 1e-5 * np.max(np.abs(table))  # far above float32's rounding of a support
    reached = values <= ordered[..., :1] + tol  # where the kernel's argmin may be
    # decided: the float64 minimum, more than tol below every other direction's value
    decided = (values == ordered[..., :1]) & (ordered[..., 1:2] - ordered[..., :1] > tol)
    could, must = reached.sum(axis=(0, 1)), decided.sum(axis=(0, 1))
    assert must.sum() > DECIDING_SAMPLE * len(facet_contacts) // 2  # most are decided
    # The kernel's count of a direction is between must and could, and the chosen ones have
    # the highest counts: as often reachable as any left out is decided.
    assert len(chosen) == count and np.all(np.diff(chosen) > 0) and chosen.max() < len(directions)
    left_out = np.setdiff1d(np.arange(len(directions)), chosen)
    assert could[chosen].min() >= must[left_out].max()
    assert must[chosen].sum() > must[left_out].sum()


def test_bucket_is_the_next_power_of_two():
    from jaxgrasp._src.sizes import bucket

    for n in [0, 1, 2, 3, 4, 5, 127, 128, 129, 2047, 2048, 2049, 70000]:
        assert bucket(n) == 2 ** int(np.ceil(np.log2(max(n, 1))))


@pytest.mark.parametrize("fingers,mu", [(4, 0.2), (3, 0.5)])
def test_bound_loop_stops_no_block_that_can_still_be_lowered(knight, fingers, mu):
    """The bound loop stops a block of candidates at a check where no bound of the block is
    above the direction's least rest support. With the directions in ascending order of their
    least rest support (as the exact blocks get them) it stops many early; the bounds are the
    minima over every direction all the same: those of the loop on the directions in their own
    and in reverse order (where it never stops), bit for bit, and NumPy's."""
    table, tables, grasp, _, facet_contacts, directions, rest = _first_iteration(
        knight, fingers, mu, seed=7
    )
    candidates = np.random.default_rng(0).choice(knight.n_points, 300, replace=False)
    order = np.argsort(np.min(rest, axis=0), kind="stable")
    got = {
        name: alg2_hull._exact_bounds(tables.exact, candidates, directions[o], rest[:, o])
        for name, o in [
            ("ascending", order),
            ("given", np.arange(len(order))),
            ("reverse", order[::-1]),
        ]
    }
    want = _support_bound(table[grasp], table[candidates], facet_contacts, directions)
    np.testing.assert_allclose(got["ascending"], want, rtol=1e-12, atol=1e-15)
    assert np.array_equal(got["ascending"], got["given"])
    assert np.array_equal(got["ascending"], got["reverse"])
    # the rule, replayed in NumPy on the ascending order, stops blocks early here
    least = np.min(rest[:, order], axis=0)
    values = np.maximum(
        rest[None, :, order], np.max(table[candidates] @ directions[order].T, 1)[:, None]
    )
    stopped = 0
    for b in range(0, len(candidates), bound_loops.LANES):
        block = values[b : b + bound_loops.LANES]
        for u in range(0, len(order), bound_loops.CHECK_EVERY):
            if least[u] >= np.max(np.min(block[:, :, :u], axis=-1, initial=np.inf)):
                stopped += 1
                # what it leaves out cannot lower a bound
                assert np.all(np.min(block[:, :, u:], axis=-1) >= np.min(block, axis=-1))
                break
    assert stopped > 0


def test_deciding_loop_gives_the_first_direction_of_least_value(knight):
    """bound_loops.deciding: for each point and column, the first direction (in the order
    given) where max(rest_j(u), h_c(u)) is least, stopping early in ascending order of the
    least rest support or not; against NumPy in float64, where a direction whose value is
    within 1e-12 of the least is taken as a tie."""
    table, tables, grasp, _, facet_contacts, directions, rest = _first_iteration(
        knight, 4, 0.2, seed=5
    )
    points = np.random.default_rng(2).choice(knight.n_points, 150, replace=False)
    values = np.maximum(rest[None], np.max(table[points] @ directions.T, 1)[:, None])
    for order in (np.argsort(np.min(rest, axis=0), kind="stable"), np.arange(len(directions))):
        ordered, rest_ordered, least = alg2_hull._in_precision(
            tables.exact, directions[order], rest[:, order]
        )
        where = bound_loops.deciding(tables.exact, points, ordered, rest_ordered, least)
        v = values[:, :, order]
        low = np.min(v, axis=-1, keepdims=True)
        first = np.argmax(v <= low + 1e-12, axis=-1)  # the first within a tie of the least
        assert where.shape == (len(points), len(facet_contacts))
        assert np.all(np.take_along_axis(v, where[..., None], -1) <= low + 1e-12)
        assert np.mean(where == first) > 0.99


@pytest.mark.parametrize("edges", [4, 8])
def test_short_maxima_are_numpys_bit_for_bit(knight, edges):
    # The NumPy supports of frictional Algorithm 2 (prefilter, cuts, Ω_C) and its bounds' maxima
    # must be the numbers np.max gives, or the ceilings would drift from the exact bounds.
    model = jg.ContactModel(4, mu=0.5, cone_edges=edges)
    with jax.enable_x64(True):
        table = object_wrenches(knight, model)[:1000]
    directions = np.random.default_rng(edges).normal(size=(37, 6))
    want = np.max(table @ directions.T, axis=1)
    assert np.array_equal(alg2_hull._supports(table, directions), want)
    values = (table.reshape(-1, 6) @ directions[0]).reshape(-1, edges)
    assert np.array_equal(alg2_hull._short_max(values), np.max(values, axis=1))
    assert np.array_equal(alg2_hull._short_max(values[:, :1]), values[:, 0])  # one edge
    bounds = np.diff(values, axis=1)  # (C, J) rows of another short width
    assert np.array_equal(alg2_hull._short_max(bounds), np.max(bounds, axis=1))
    few = table[:4]  # a grasp's own contacts: np.max itself
    assert np.array_equal(alg2_hull._supports(few, directions), np.max(few @ directions.T, axis=1))


@pytest.mark.parametrize("fingers", [3, 4, 5])
def test_rest_support_is_the_maximum_over_the_other_contacts(fingers):
    """rest_j(u), the support of a grasp without contact j (compiled loops): a plain maximum
    over the other contacts, ties included (a contact given twice, and every support equal
    along one direction), to the rounding of a dot product (its six products are summed in
    another order than BLAS's)."""
    rng = np.random.default_rng(fingers)
    own = rng.normal(size=(fingers, 8, 6))
    own[1] = own[0]
    directions = rng.normal(size=(40, 6))
    directions[3] = 0.0
    for facet_contacts in [list(range(fingers)), [1], [fingers - 1, 0]]:
        for u in [directions, directions[5:6]]:  # the bound's directions, and a cut's one
            support = np.max(own @ u.T, axis=1)  # (n, U)
            others = [[i for i in range(fingers) if i != j] for j in facet_contacts]
            want = np.stack([np.max(support[rows], axis=0) for rows in others])
            got = alg2_hull._rest_support(own, u, facet_contacts)
            np.testing.assert_allclose(got, want, rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("fingers,mu", [(4, 0.2), (3, 0.5)])
def test_rest_support_rounding_changes_no_best_swap(knight, fingers, mu, monkeypatch):
    """The rests' supports come from compiled loops, whose dot products may round otherwise
    than a BLAS product in the last bit. "best" takes the same swaps either way (grasps,
    histories, qualities bit for bit): among the swaps within TIE_RTOL of the best it takes
    the lowest point, whatever order they are tried in. "first" takes the first improving
    swap in bound order, and a bound that moves by a last bit can reorder candidates whose
    bounds agree to it, so its path may differ (2 of 20 W2 restarts did when the loops came
    in); its swaps still improve and its final grasps are still local optima, which
    test_against_reference checks by brute force."""
    model = jg.ContactModel(fingers, mu=mu, cone_edges=8)
    grasps = jg.find_fc_grasps(knight, model, restarts=6, seed=7).grasps
    compiled = jg.optimize(knight, model, grasps, strategy="best")

    def blas(own, directions, facet_contacts):
        support = np.max(own @ directions.T, axis=1)  # (n, U)
        return np.stack([np.max(np.delete(support, j, axis=0), axis=0) for j in facet_contacts])

    monkeypatch.setattr(alg2_hull, "_rest_support", blas)
    plain = jg.optimize(knight, model, grasps, strategy="best")
    assert plain.iterations.sum() >= 12
    np.testing.assert_array_equal(compiled.grasps, plain.grasps)
    np.testing.assert_array_equal(compiled.history, plain.history)
    np.testing.assert_array_equal(compiled.quality, plain.quality)


def test_first_of_each_row_is_np_uniques_first_occurrences(knight):
    """The bound directions' repeats are dropped as np.unique of the rows as bytes drops them
    (each distinct row's first occurrence, in index order): on the first iteration's own
    directions with their repeats, on rows repeated many times over, and where two different
    rows share the sort key."""

    def want(rows):
        as_bytes = np.ascontiguousarray(rows).view(np.dtype((np.void, 48))).ravel()
        return np.sort(np.unique(as_bytes, return_index=True)[1])

    table, _, grasp, _, facet_contacts, _, _ = _first_iteration(knight, 4, 0.2, seed=3)
    current = hull(table[grasp].reshape(-1, 6))
    normals = [current.equations[:, :6]]
    for j in facet_contacts:
        normals.append(hull(np.delete(table[grasp], j, axis=0).reshape(-1, 6)).equations[:, :6])
    rows = np.round(np.concatenate(normals), 9) + 0.0
    first = alg2_hull._first_of_each(rows)
    assert len(first) < len(rows)  # the hulls share facets: there are repeats
    np.testing.assert_array_equal(first, want(rows))
    rng = np.random.default_rng(0)
    many = rng.normal(size=(50, 6))[rng.integers(0, 50, 2000)]
    np.testing.assert_array_equal(alg2_hull._first_of_each(many), want(many))
    assert len(alg2_hull._first_of_each(many)) == len(np.unique(many, axis=0))
    # sqrt(2) * 1.0 is the key of both: different rows, one key
    shared = np.zeros((4, 6))
    shared[0, 0] = shared[2, 0] = np.sqrt(2.0)
    shared[1, 1] = shared[3, 1] = 1.0
    np.testing.assert_array_equal(alg2_hull._first_of_each(shared), [0, 1])


def _pairs(take, sizes=(1, 3, 8, 50)):
    """Every (flat, bound) pair that in_bound_order's take(size) gives, asked for in batches of
    the sizes in turn."""
    got = []
    for size in itertools.cycle(sizes):
        flats, bounds = take(size)
        assert len(flats) == len(bounds) <= size
        got += list(zip(flats.tolist(), bounds.tolist()))
        if len(flats) < size:
            assert len(take(size)[0]) == 0  # a batch short of its size is the last
            return got


@pytest.mark.parametrize("shape", [(7, 3), (400, 4), (3000, 2)])
def test_in_bound_order_is_a_stable_argsort_made_lazily(shape):
    """The candidates come in the order of NumPy's stable argsort of their exact bounds (ties,
    many here, in index order), in batches of any size, those at or below the floor never, and
    a search that stops early has made few rows exact."""
    rng = np.random.default_rng(shape[0])
    n_rows, n_cols = shape
    bounds = rng.integers(0, 50, shape).astype(float) / 7  # many exact ties
    ceilings = bounds + rng.integers(0, 20, shape) / 7 * (rng.random(shape) < 0.7)
    made = []

    def exact(rows):
        made.extend(rows.tolist())
        return bounds[rows]

    def order(rows, floor):
        return _pairs(alg2_hull.in_bound_order(rows, ceilings[rows], exact, n_cols, floor))

    rows = np.arange(n_rows)
    want = np.argsort(-bounds, axis=None, kind="stable")
    got = order(rows, -np.inf)
    np.testing.assert_array_equal([flat for flat, _ in got], want)
    np.testing.assert_array_equal([b for _, b in got], bounds.ravel()[want])
    assert sorted(made) == list(range(n_rows))  # each row made exact once
    made.clear()
    first = alg2_hull.in_bound_order(rows, ceilings, exact, n_cols, -np.inf)(1)
    assert (first[0].tolist(), first[1].tolist()) == ([got[0][0]], [got[0][1]])
    assert len(made) < n_rows or n_rows <= 128
    # a floor, and rows given in another order, a subset: the same order of what is left
    floor = np.median(bounds)
    subset = rng.permutation(n_rows)[: max(1, n_rows // 2)]
    keep = np.isin(want // n_cols, subset) & (bounds.ravel()[want] > floor)
    np.testing.assert_array_equal([f for f, _ in order(subset, floor)], want[keep])
    # closer ceilings first (between the exact bounds and the ceilings, the exact ones for
    # some rows): the same order, each row tightened and made exact once at most, and fewer
    # rows made exact for the first pair
    closer = np.where(rng.random(shape) < 0.5, bounds, (bounds + ceilings) / 2)
    tightened = []

    def tighter(rows):
        tightened.extend(rows.tolist())
        return closer[rows]

    for floor in (-np.inf, np.median(bounds)):
        made.clear()
        got = _pairs(alg2_hull.in_bound_order(rows, ceilings, exact, n_cols, floor, tighter))
        keep = bounds.ravel()[want] > floor
        np.testing.assert_array_equal([flat for flat, _ in got], want[keep])
        assert len(set(made)) == len(made) and len(set(tightened)) == len(tightened)
        tightened.clear()
    made.clear()
    alg2_hull.in_bound_order(rows, ceilings, exact, n_cols, -np.inf, tighter)(1)
    with_closer = len(made)
    made.clear()
    alg2_hull.in_bound_order(rows, ceilings, exact, n_cols, -np.inf)(1)
    assert with_closer <= len(made) and (with_closer < len(made) or n_rows <= 128)


def _batches(pairs):
    """A take(size) that gives the (flat, bound) pairs in turn, as in_bound_order's does."""
    pairs = iter(pairs)

    def take(size):
        batch = list(itertools.islice(pairs, size))
        return np.array([f for f, _ in batch], np.int64), np.array([b for _, b in batch])

    return take


def test_uncut_yields_what_checking_each_pair_in_turn_yields():
    """_uncut computes cut bounds a block of pairs at a time, catches up with directions added
    while a block is tried and passes over ruled-out pairs in one step; it must yield exactly
    the pairs that a plain walk yields, checking each pair in turn (its bound against the stop,
    then min_u max(rest_j(u), h_c(u)) over every direction held at that moment, computed
    directly, against the limit), with directions added after some of the pairs yielded."""
    rng = np.random.default_rng(3)
    own = rng.normal(size=(4, 8, 6))
    facet_contacts = np.array([0, 2, 3])
    n_cols = len(facet_contacts)
    candidate_wrenches = rng.normal(size=(300, 8, 6))
    rests = [np.delete(own, j, axis=0) for j in facet_contacts]

    def facets(k):  # hull equations (unit normal, offset): offsets -0.1 cut a ball of 0.5
        normals = rng.normal(size=(k, 6))
        return np.column_stack(
            [normals / np.linalg.norm(normals, axis=1, keepdims=True), np.full(k, -0.1)]
        )

    first, later = facets(40), [facets(5) for _ in range(200)]
    flats = rng.permutation(300 * n_cols)
    bounds = np.sort(rng.random(len(flats)))[::-1]
    order = list(zip(flats.tolist(), bounds.tolist()))

    def direct(directions, flat):
        c, col = divmod(flat, n_cols)
        rest = np.max(rests[col] @ directions.T, axis=(0, 1))
        return np.min(np.maximum(rest, np.max(candidate_wrenches[c] @ directions.T, axis=0)))

    limit = np.median([direct(first[:, :6], f) for f in flats[:200]])

    def reaches(bound):
        return bound > 0.1

    def walk(pairs, cuts):
        got = []
        for pair in pairs:
            got.append(pair)
            if len(got) % 3 == 1:
                cuts.add(later[len(got)], 0.5)  # directions added in the middle of a block
        return got

    cuts = alg2_hull._Cuts(own, facet_contacts)
    cuts.add(first, 0.5)
    fast = walk(
        alg2_hull._uncut(_batches(order), n_cols, cuts, candidate_wrenches, lambda: limit, reaches),
        cuts,
    )

    def plain(cuts):
        for flat, bound in order:
            if not reaches(bound):
                return
            if direct(cuts.directions, flat) > limit:
                yield flat, bound

    cuts = alg2_hull._Cuts(own, facet_contacts)
    cuts.add(first, 0.5)
    want = walk(plain(cuts), cuts)
    assert fast == want
    assert 50 < len(want) < len(order) / 2  # many pairs ruled out, many not


@pytest.mark.parametrize(
    "fingers,mu,strategy", [(4, 0.2, "first"), (4, 0.2, "best"), (3, 0.5, "first")]
)
def test_carried_cuts_change_no_swap_and_spare_proofs(knight, fingers, mu, strategy, monkeypatch):
    """The cut directions carried from one iteration to the next only skip candidates that
    cannot improve: with and without them, frictional Algorithm 2 takes the same swaps (grasps,
    histories, qualities bit for bit, "first" included, whose path follows the bound order).
    And they do skip: fewer candidates need a polar walk or a hull."""
    model = jg.ContactModel(fingers, mu=mu, cone_edges=8)
    grasps = jg.find_fc_grasps(knight, model, restarts=6, seed=7).grasps
    calls = []

    def counted(fn):
        def wrapper(*args):
            calls.append(fn.__name__)
            return fn(*args)

        return wrapper

    monkeypatch.setattr(alg2_hull, "short_direction", counted(alg2_hull.short_direction))
    monkeypatch.setattr(alg2_hull, "quality_hull", counted(alg2_hull.quality_hull))
    runs = {}
    for kept in (0, 64):
        monkeypatch.setattr(alg2_hull, "CARRIED_CUTS", kept)
        calls.clear()
        runs[kept] = jg.optimize(knight, model, grasps, strategy=strategy), len(calls)
    (plain, plain_calls), (carried, carried_calls) = runs[0], runs[64]
    assert plain.iterations.sum() >= 12
    np.testing.assert_array_equal(carried.grasps, plain.grasps)
    np.testing.assert_array_equal(carried.history, plain.history)
    np.testing.assert_array_equal(carried.quality, plain.quality)
    assert carried_calls < plain_calls


@pytest.mark.parametrize("fingers,mu", [(4, 0.2), (3, 0.5)])
def test_quality_hull_is_the_merged_hulls_radius(knight, fingers, mu):
    """Qualities come from Qhull without pre-merging, checked to be supporting: on force-closure
    grasps (bases plus completions, each needing its hull) the radius is the default merged
    hull's and the SVD-refined reference's."""
    from jaxgrasp._src.hull import ball_radius, quality_hull
    from jaxgrasp._src.results import completion_grasps

    model = jg.ContactModel(fingers, mu=mu, cone_edges=8)
    table = object_wrenches(knight, model)
    fc = jg.find_fc_grasps(knight, model, restarts=4, seed=5)
    grasps = np.concatenate(
        [completion_grasps(b, c[:10]) for b, c, ok in zip(fc.bases, fc.completions, fc.found) if ok]
    )
    assert len(grasps) >= 20
    for g in grasps:
        w = table[g].reshape(-1, 6)
        q = ball_radius(quality_hull(w))
        assert q > 0
        np.testing.assert_allclose(q, ball_radius(hull(w)), rtol=1e-12)
        np.testing.assert_allclose(q, ref_quality(w), rtol=1e-9)


def test_quality_hull_falls_back_when_a_facet_is_crossed(knight, monkeypatch):
    """An unmerged hull whose facet the points cross (here made so by hand) is not trusted: the
    merged hull decides."""
    from jaxgrasp._src import hull as hull_module

    model = jg.ContactModel(4, mu=0.5, cone_edges=8)
    w = object_wrenches(knight, model)[jg.find_fc_grasps(knight, model, seed=1).grasps[0]]
    w = w.reshape(-1, 6)
    real = hull_module._unmerged

    def crossed(points):
        h = real(points)
        equations = h.equations.copy()
        nearest = np.argmax(equations[:, -1])  # its nearest facet moves inward by 0.01:
        equations[nearest, -1] += 0.01  # a smaller radius, if it were believed
        return hull_module.Facets(equations, h.simplices)

    monkeypatch.setattr(hull_module, "_unmerged", crossed)
    q = hull_module.ball_radius(hull_module.quality_hull(w))
    np.testing.assert_allclose(q, ref_quality(w), rtol=1e-9)
    assert q == hull_module.ball_radius(hull(w))


def test_unmerged_hull_is_convexhulls_bit_for_bit(knight, monkeypatch):
    """The unmerged Qhull run without SciPy's ConvexHull (which also computes volume and area)
    gives ConvexHull's own facets, equations and simplices bit for bit, on wrench sets of three
    and four contacts and random points; and where SciPy's private wrapper is not as expected,
    ConvexHull itself is used."""
    import scipy.spatial
    import scipy.spatial._qhull

    from jaxgrasp._src import hull as hull_module

    model = jg.ContactModel(4, mu=0.5, cone_edges=8)
    table = object_wrenches(knight, model)
    sets = [table[g].reshape(-1, 6) for g in jg.find_fc_grasps(knight, model, seed=2).grasps]
    sets += [s[8:] for s in sets]  # three contacts (24 wrenches)
    sets.append(np.random.default_rng(0).normal(size=(40, 6)))
    for points in sets:
        want = scipy.spatial.ConvexHull(points, qhull_options="Q0")
        got = hull_module._unmerged(points)
        assert isinstance(got, hull_module.Facets)
        assert np.array_equal(got.equations, want.equations)
        assert np.array_equal(got.simplices, want.simplices)

    def changed(*args, **kwargs):
        raise TypeError("another signature")

    monkeypatch.setattr(scipy.spatial._qhull, "_Qhull", changed)
    got = hull_module._unmerged(sets[0])
    assert isinstance(got, scipy.spatial.ConvexHull)
    assert np.array_equal(
        got.equations, scipy.spatial.ConvexHull(sets[0], qhull_options="Q0").equations
    )
    with pytest.raises(scipy.spatial.QhullError):  # what quality_hull catches, as before
        hull_module._unmerged(np.zeros((3, 6)))


def test_quality_hull_of_a_nearly_flat_set_is_none():
    """As the merged hull: wrenches within rounding of a hyperplane are not full-dimensional
    (quality 0), even where the unmerged run would build a sliver hull around the origin."""
    from jaxgrasp._src.hull import largest_ball, quality_hull

    rng = np.random.default_rng(7)
    w = rng.normal(size=(32, 6))
    w[:, 5] = 1e-11 * rng.normal(size=32)  # Qhull builds a sliver hull of radius 1.3e-11 here
    w -= w.mean(axis=0)  # the origin inside, in the flat five dimensions
    assert hull(w) is None
    assert quality_hull(w) is None and largest_ball(w) == 0.0


def test_traced_kernels_kept_on_disk_give_the_same_results(knight, tmp_path, monkeypatch):
    """With the cache on, a kernel's traced program is written once and read back by a new
    process (here: the in-memory executables dropped) instead of tracing again: the results
    stay the same to the last bit, frictional (a NamedTuple in) and seven-finger (one out)."""
    from jaxgrasp._src import compilation

    cases = [(jg.ContactModel(4, mu=0.5), "first"), (jg.ContactModel(7), "best")]

    def run():
        monkeypatch.setattr(compilation, "_EXECUTABLES", {})
        out = []
        for model, strategy in cases:
            res = jg.synthesize(
                knight, model, restarts=2, seed=4, strategy=strategy, max_iter_opt=3
            )
            out += [res.initial, res.opt.grasps, res.opt.quality, res.fc.completions]
        return out

    def same(a, b):
        return all(
            np.array_equal(x, y) if not isinstance(x, list) else all(map(np.array_equal, x, y))
            for x, y in zip(a, b)
        )

    plain = run()
    monkeypatch.setattr(compilation, "_TRACED_FOLDER", [str(tmp_path)])
    written = run()
    files = sorted(tmp_path.iterdir())
    assert len(files) >= 4 and same(plain, written)

    def no_tracing(*args, **kwargs):
        raise AssertionError("traced again although the trace is on disk")

    monkeypatch.setattr(compilation.export, "export", no_tracing)
    assert same(plain, run()) and sorted(tmp_path.iterdir()) == files


def test_a_damaged_traced_kernel_is_traced_again(tmp_path, monkeypatch):
    """A traced program cut short on disk (a crash while writing) or left by another build is
    traced again and rewritten, never an error; a folder that cannot be written is no error."""
    from jaxgrasp._src import alg1, compilation

    def keys():
        monkeypatch.setattr(compilation, "_EXECUTABLES", {})
        with jax.enable_x64(True):
            return np.asarray(alg1.restart_keys(7, 0, 5))

    expected = keys()
    monkeypatch.setattr(compilation, "_TRACED_FOLDER", [str(tmp_path)])
    assert np.array_equal(keys(), expected)
    (path,) = tmp_path.iterdir()
    whole = path.read_bytes()
    path.write_bytes(whole[: len(whole) // 2])
    assert np.array_equal(keys(), expected) and path.read_bytes() == whole
    blocked = tmp_path / "not-a-folder"
    blocked.write_text("a file where the folder should be")
    monkeypatch.setattr(compilation, "_TRACED_FOLDER", [str(blocked)])
    assert np.array_equal(keys(), expected)


def test_a_kernel_jax_export_cannot_name_still_runs(tmp_path, monkeypatch):
    """A NamedTuple jax.export has no name for (not compilation.traced_tree): the kernel is
    lowered as without the cache, and nothing is written."""
    import typing

    from jaxgrasp._src import compilation

    class Pair(typing.NamedTuple):
        low: jax.Array
        high: jax.Array

    kernel = jax.jit(lambda x: Pair(jnp.min(x), jnp.max(x)))
    monkeypatch.setattr(compilation, "_TRACED_FOLDER", [str(tmp_path)])
    out = compilation.run(kernel, jnp.arange(5.0))
    assert isinstance(out, Pair) and (float(out.low), float(out.high)) == (0.0, 4.0)
    assert list(tmp_path.iterdir()) == []


def test_first_pass_bounds_are_float64_bounds_to_the_margin(knight):
    """The first pass's float32 bounds over a few directions (the polygon form's loop, and the
    edges' loop that a table not of that form gets) are NumPy's float64 ones to BoundTables'
    margin, for a number of candidates that leaves the last block of lanes part full."""
    from jaxgrasp._src.sizes import BOUND_FIRST_PASS

    table, tables, grasp, _, facet_contacts, directions, rest = _first_iteration(
        knight, 4, 0.2, seed=7
    )
    rng = np.random.default_rng(1)
    candidates = rng.integers(0, knight.n_points, 5 * bound_loops.LANES + 7)
    pick = rng.choice(len(directions), BOUND_FIRST_PASS, replace=False)
    assert tables.polygons is not None
    got = alg2_hull._first_pass(tables, candidates, directions[pick], rest[:, pick])
    edges = alg2_hull._first_pass(
        tables._replace(polygons=None, terms=None), candidates, directions[pick], rest[:, pick]
    )
    assert got.shape == (len(candidates), len(facet_contacts)) and got.dtype == np.float64
    reference = _support_bound(table[grasp], table[candidates], facet_contacts, directions[pick])
    np.testing.assert_allclose(got, reference, rtol=0, atol=tables.margin / 10)
    np.testing.assert_allclose(edges, reference, rtol=0, atol=tables.margin / 10)


@pytest.mark.parametrize("edges", [1, 3, 8, 12])
def test_beyond_is_the_float64_classification_of_every_point(knight, edges):
    """Ω_C (alg2_hull._beyond: float32 on the polygon form, float64 where that cannot decide;
    12 edges have no polygon form and use the table) is NumPy's float64 classification of
    every point: on random planes, on a grasp hull's facets (whose own wrenches lie on them),
    and on planes that put one point just beyond the tolerance and another just short of it,
    far closer than float32 can tell apart."""
    mu = 0.0 if edges == 1 else 0.4
    model = jg.ContactModel(4 if mu else 8, mu=mu, cone_edges=max(edges, 3))
    table = object_wrenches(knight, model)
    tables = alg2_hull.bound_tables(table)
    assert (tables.polygon_rows is None) == (edges > 8)
    rng = np.random.default_rng(edges)
    normals = rng.normal(size=(6, 6))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    planes = []
    for e in normals:
        heights = np.max(np.einsum("nek,k->ne", table, e), axis=1)
        planes.append(np.append(e, -np.quantile(heights, 0.9)))
        near, far = rng.choice(knight.n_points, 2, replace=False)
        planes.append(np.append(e, 2 * CLASSIFY_TOL - heights[near]))  # near: just beyond
        planes.append(np.append(e, 0.5 * CLASSIFY_TOL - heights[far]))  # far: just short
    grasp = rng.choice(knight.n_points, 4 if mu else 8, replace=False)
    planes += list(hull(table[grasp].reshape(-1, 6)).equations[:20])
    for plane in planes:
        heights = np.max(np.einsum("nek,k->ne", table, plane[:6]), axis=1) + plane[6]
        assert np.min(np.abs(heights - CLASSIFY_TOL)) > 1e-13  # no point on the tolerance
        np.testing.assert_array_equal(alg2_hull._beyond(tables, plane), heights > CLASSIFY_TOL)


@pytest.mark.parametrize("edges", [1, 3, 5, 8])
def test_polygon_first_pass_is_the_support_bound_for_any_edges_and_columns(knight, edges):
    """The polygon form holds the table's wrenches (one to three edges fit any wrenches, more
    the linearised cone's polygon; one edge: frictionless), and its loop gives NumPy's float64
    bounds to the margin for one to six columns (groups of POLYGON_COLUMNS, the last part
    full); a table with more edges than the loop writes out, or whose wrenches are no polygon,
    has none."""
    mu = 0.0 if edges == 1 else 0.4
    model = jg.ContactModel(4 if mu else 8, mu=mu, cone_edges=max(edges, 3))
    table = object_wrenches(knight, model)
    assert table.shape[1] == edges
    tables = alg2_hull.bound_tables(table)
    assert tables.polygons is not None and tables.polygons.shape == (knight.n_points, 3, 6)
    rng = np.random.default_rng(edges)
    grasp = rng.choice(knight.n_points, 6, replace=False)
    candidates = rng.integers(0, knight.n_points, 2 * bound_loops.LANES + 5)
    directions = rng.normal(size=(40, 6))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    for columns in (1, 4, 6):
        facet_contacts = np.arange(columns)
        reference = _support_bound(table[grasp], table[candidates], facet_contacts, directions)
        h_own = np.max(np.einsum("nmk,uk->nmu", table[grasp], directions), axis=1)
        rest = np.stack([np.max(np.delete(h_own, j, axis=0), axis=0) for j in facet_contacts])
        got = alg2_hull._first_pass(tables, candidates, directions, rest)
        np.testing.assert_allclose(got, reference, rtol=0, atol=tables.margin / 10)
        # directions in ascending order of their least rest support: blocks may stop early
        ascending = np.argsort(np.min(rest, axis=0), kind="stable")
        got = alg2_hull._first_pass(tables, candidates, directions[ascending], rest[:, ascending])
        np.testing.assert_allclose(got, reference, rtol=0, atol=tables.margin / 10)
    wide = object_wrenches(knight, jg.ContactModel(4, mu=0.4, cone_edges=12))
    assert polygon_facets.polygon_form(wide) is None
    bent = table.copy()
    bent[0, -1] *= 1.01  # one wrench off its polygon (with one to three edges there is none)
    assert (polygon_facets.polygon_form(bent) is None) == (edges > 3)
