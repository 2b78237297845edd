"""Algorithm 1: statuses, termination and the no-FC cases (the reference tests check C2)."""

import jax
import numpy as np
import pytest

import jaxgrasp as jg
from jaxgrasp._src.results import completion_grasps


def sphere_cloud(n=400, seed=0):
    """Exact sphere: every normal passes through the centre, so no torque at all."""
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    return jg.GraspObject.from_points(2.0 * p, -p, np.zeros(3))


def cylinder_cloud(n=600, seed=0):
    """Exact cylinder: no normal has a torque about the axis."""
    rng = np.random.default_rng(seed)
    t = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(-1, 1, n)
    side = np.column_stack([np.cos(t), np.sin(t), z])
    normals = -np.column_stack([np.cos(t), np.sin(t), np.zeros(n)])
    caps = np.column_stack([0.5 * np.cos(t[:100]), 0.5 * np.sin(t[:100]), np.sign(z[:100])])
    cap_normals = np.column_stack([np.zeros((100, 2)), -np.sign(z[:100])])
    return jg.GraspObject.from_points(
        np.vstack([side, caps]), np.vstack([normals, cap_normals]), np.zeros(3)
    )


@pytest.mark.parametrize("make", [sphere_cloud, cylinder_cloud])
def test_no_frictionless_fc_on_sphere_or_cylinder(make):
    obj = make()
    fc = jg.find_fc_grasps(obj, jg.ContactModel(7), restarts=4, seed=0)
    assert not fc.found.any()
    assert set(fc.status) == {"no_fc_possible"}
    assert np.all(fc.iterations == 0)
    assert np.all(fc.grasps == -1)
    assert all(len(c) == 0 for c in fc.completions)


def test_sphere_with_friction_has_fc():
    fc = jg.find_fc_grasps(sphere_cloud(), jg.ContactModel(4, mu=0.5, cone_edges=6), restarts=2)
    assert fc.found.all()


def antipodal_pairs_cloud(seed=0):
    """Twelve contacts whose wrenches are ±w_1..±w_6: the origin is inside the hull of all of
    them, yet no seven positively span R^6 (seven must contain one pair ±w_k and five single
    w_j, and a functional vanishing on w_k and negative on the five separates them)."""
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(6, 3))
    n = rng.normal(size=(6, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    # p + t n with normal -n has wrench (-n, -(p - c) x n): the exact opposite.
    return jg.GraspObject.from_points(np.vstack([p, p + 0.5 * n]), np.vstack([n, -n]), np.zeros(3))


def test_search_ends_when_no_seven_contacts_work():
    obj = antipodal_pairs_cloud()
    fc = jg.find_fc_grasps(obj, jg.ContactModel(7), restarts=8, seed=0, max_iter=50)
    assert not fc.found.any()
    assert set(fc.status) <= {"exhausted", "max_iter"}
    assert np.all(fc.iterations <= 50)


@pytest.mark.parametrize("max_iter", [0, 1, 3])
def test_never_runs_past_max_iter(max_iter):
    # On the box most first draws put every finger on the two large faces: C2 is empty.
    fc = jg.find_fc_grasps(
        jg.load_object("box"), jg.ContactModel(7), restarts=32, seed=0, max_iter=max_iter
    )
    assert np.all(fc.iterations <= max_iter)
    assert set(fc.status) <= {"found", "max_iter"}
    assert np.all((fc.status == "max_iter") == ~fc.found)
    assert np.all(fc.iterations[fc.status == "max_iter"] == max_iter)
    if max_iter == 0:
        assert (~fc.found).any(), "the box should need replacements in some restart"


def test_replacements_reach_fc_on_the_box():
    fc = jg.find_fc_grasps(jg.load_object("box"), jg.ContactModel(7), restarts=32, seed=0)
    assert fc.found.all()
    assert (fc.iterations > 0).any()
    assert jg.is_force_closure(jg.load_object("box"), jg.ContactModel(7), fc.grasps).all()


def test_grasp_is_base_plus_a_completion():
    obj, model = jg.load_object("knight"), jg.ContactModel(7)
    fc = jg.find_fc_grasps(obj, model, restarts=8, seed=1)
    for r in np.flatnonzero(fc.found):
        assert np.array_equal(fc.grasps[r, :6], fc.bases[r])
        assert fc.grasps[r, 6] in fc.completions[r]
        assert not np.isin(fc.completions[r], fc.bases[r]).any()


def test_modes_on_two_finger_bases():
    """Three frictional fingers: S (two contacts) spans only a hyperplane of R^6."""
    obj, model = jg.load_object("knight"), jg.ContactModel(3, mu=0.5, cone_edges=8)
    any_ = jg.find_fc_grasps(obj, model, restarts=3, seed=0, mode="any")
    all_ = jg.find_fc_grasps(obj, model, restarts=3, seed=0, mode="all")
    assert any_.found.all()
    compared = 0
    for r in range(3):
        if np.array_equal(any_.bases[r], all_.bases[r]):
            assert set(all_.completions[r]) <= set(any_.completions[r])
            compared += 1
        g = completion_grasps(any_.bases[r], any_.completions[r])
        assert jg.is_force_closure(obj, model, g).all()
    assert compared >= 1  # the modes' bases coincided somewhere, so the subset was checked


def test_two_antipodal_frictional_contacts_span_all_of_their_hyperplane():
    """Two opposite contacts with friction: the origin is inside the hull of S within H0, so
    cone(S) has no facets and every contact with wrenches on both sides of H0 completes S."""
    from reference import ref_force_closure_lp

    from jaxgrasp._src import alg1, hull
    from jaxgrasp._src.contact import object_wrenches

    obj, model = jg.load_object("box"), jg.ContactModel(3, mu=0.5, cone_edges=8)
    top = np.flatnonzero(obj.normals[:, 2] < -0.99)
    bottom = np.flatnonzero(obj.normals[:, 2] > 0.99)
    gap = np.linalg.norm(obj.points[top, None, :2] - obj.points[None, bottom, :2], axis=2)
    i, j = np.unravel_index(np.argmin(gap), gap.shape)
    base = np.array([top[i], bottom[j]])
    with jax.enable_x64(True):
        table = object_wrenches(obj, model)
        normals, u = hull.cone_facets(table[base].reshape(-1, 6))
        assert len(normals) == 0 and u is not None
        _, c2 = alg1.classify_against_cone(obj, model, base, "any")
    rng = np.random.default_rng(0)
    inside, outside = np.flatnonzero(c2), np.setdiff1d(np.flatnonzero(~c2), base)
    assert len(inside) and len(outside)
    for c in rng.choice(inside, 10, replace=False):
        assert ref_force_closure_lp(table[np.r_[base, c]].reshape(-1, 6)), c
    for c in rng.choice(outside, min(10, len(outside)), replace=False):
        assert not ref_force_closure_lp(table[np.r_[base, c]].reshape(-1, 6)), c


def test_initial_sets_are_uniform_and_distinct():
    """Restart i's first S: distinct contacts, every ordered choice equally likely (chi-square)."""
    from scipy.stats import chisquare

    from jaxgrasp._src import alg1

    with jax.enable_x64(True):
        keys = jax.random.split(jax.random.PRNGKey(1), 60_000)
        sets = np.asarray(jax.jit(jax.vmap(lambda k: alg1._initial_set(k, 5, 3)))(keys))
    assert np.all(
        (sets[:, 0] != sets[:, 1]) & (sets[:, 0] != sets[:, 2]) & (sets[:, 1] != sets[:, 2])
    )
    assert sets.min() == 0 and sets.max() == 4
    counts = np.bincount(sets[:, 0] * 25 + sets[:, 1] * 5 + sets[:, 2], minlength=125)
    observed = counts[counts > 0]
    assert len(observed) == 60  # 5 * 4 * 3 ordered choices
    assert chisquare(observed).pvalue > 1e-4


@pytest.mark.parametrize("restarts,size", [(1, 3), (37, 3), (64, 2), (5, 5)])
def test_restart_starts_are_each_keys_own_draws(restarts, size):
    """The restarts' starts in one padded kernel are what each key draws alone, eagerly: its
    first S (_initial_set) and its replacements' key (the second of its split), bit for bit,
    whatever the number of restarts beside it."""
    from jaxgrasp._src import alg1

    with jax.enable_x64(True):
        keys = np.asarray(alg1.restart_keys(3, 11, restarts))
        starts = alg1._restart_starts(keys, 1000, size)
        assert len(starts) == restarts
        for key, (base, step) in zip(keys, starts):
            np.testing.assert_array_equal(base, np.asarray(alg1._initial_set(key, 1000, size)))
            np.testing.assert_array_equal(step, np.asarray(alg1._split(key)[1]))
            assert base.dtype == np.int64 and step.dtype == np.uint32


@pytest.mark.parametrize("model", [jg.ContactModel(4, mu=0.5), jg.ContactModel(7)])
def test_wrench_rows_and_blocks_are_the_table_bit_for_bit(knight, model):
    """Frictional Algorithm 1 never builds the (N, m, 6) table: the rows it computes instead
    (of S, of a new point, block by block) must be the table's, to the last bit."""
    from jaxgrasp._src.contact import object_wrenches, point_wrenches, wrench_blocks

    table = object_wrenches(knight, model)
    rows = np.random.default_rng(0).integers(0, knight.n_points, 40)
    assert np.array_equal(point_wrenches(knight, model, rows), table[rows])
    blocks = list(wrench_blocks(knight, model, block=777))
    assert [start for start, _ in blocks] == list(range(0, knight.n_points, 777))
    assert np.array_equal(np.concatenate([w for _, w in blocks]), table)


@pytest.mark.parametrize(
    "make, model",
    [
        (lambda: jg.load_object("knight"), jg.ContactModel(4, mu=0.5)),
        (lambda: jg.load_object("box"), jg.ContactModel(3, mu=0.2, cone_edges=5)),
        (sphere_cloud, jg.ContactModel(7)),  # no torques: rank 3
    ],
)
def test_feasibility_pass_in_blocks_is_the_whole_tables(make, model, monkeypatch):
    """The feasibility check's pass, in blocks of 777 points: the same rank decision as an SVD
    of every wrench (the knight and box by the support points' certificate, the torque-free
    sphere by the blockwise QR), and the same support wrenches as an argmax over all of them."""
    import functools

    from jaxgrasp._src import alg1, contact, hull

    obj = make()
    monkeypatch.setattr(alg1, "wrench_blocks", functools.partial(contact.wrench_blocks, block=777))
    flat = contact.object_wrenches(obj, model).reshape(-1, 6)
    directions = alg1._fixed_directions(40, seed=3)
    spans, support = alg1._rank_and_support(obj, model, directions)
    assert spans == (hull.rank(flat) == 6)
    assert np.array_equal(support, flat[np.unique(np.argmax(directions @ flat.T, axis=1))])


def test_rank_decision_without_a_certificate_from_the_support_points(knight):
    """Too few support points to certify the rank (one direction, one point): the second pass,
    a blockwise QR of every wrench, decides, as an SVD of all of them does."""
    from jaxgrasp._src import alg1, contact, hull

    model = jg.ContactModel(4, mu=0.2)
    flat = contact.object_wrenches(knight, model).reshape(-1, 6)
    spans, support = alg1._rank_and_support(knight, model, np.eye(6)[:1])
    assert len(support) == 1
    assert spans == (hull.rank(flat) == 6) and spans


def numpy_cone_classes(table, base, normals, u):
    """(c1, c2_any, c2_all, unsure) of every point in plain NumPy, from cone(S)'s facet normals:
    the formulas of Algorithm 1 written out over the whole (N, m, 6) table; unsure marks the
    points with a value within 1e-9 of a threshold (relative to |z| for z), where rounding may
    decide."""
    tol = 1e-10
    if u is None:
        d = table @ normals.T  # (N, m, F)
        lo, hi = d.min(axis=-1), d.max(axis=-1)
        c1, c2 = np.all(hi < tol, axis=1), lo > tol
        c2_any, c2_all = c2.any(axis=1), c2.all(axis=1)
        unsure = np.any(np.abs(d - tol) < 1e-9, axis=(1, 2))
    else:
        side = table @ u  # (N, m)
        pair = (side[:, :, None] > tol) & (side[:, None, :] < -tol)
        z = -side[:, None, :, None] * table[:, :, None, :] + side[:, :, None, None] * table[:, None]
        d = z @ normals.T  # (N, m, m, F)
        scale = np.linalg.norm(z, axis=-1)
        in_c2 = d.min(axis=-1) > tol * scale
        c1 = np.zeros(len(table), bool)
        c2_any = np.any(pair & in_c2, axis=(1, 2))
        c2_all = c2_any & np.all(~pair | in_c2, axis=(1, 2))
        near = np.abs(d - tol * scale[..., None]) < 1e-9 * scale[..., None]
        unsure = np.any(pair[..., None] & near, axis=(1, 2, 3))
        unsure |= np.any(np.abs(np.abs(side) - tol) < 1e-9, axis=1)
    c1[base], c2_any[base], c2_all[base] = True, False, False
    return c1, c2_any, c2_all, unsure


def test_cone_facets_are_qhulls_facets_through_the_origin_each_once(knight):
    """cone(S)'s facets are the facets of SciPy's hull of S and the origin that pass through
    the origin, each hyperplane once (Qhull's triangulated output repeats a non-simplicial
    facet's for each of its simplices), every one a supporting hyperplane of S."""
    from scipy.spatial import ConvexHull

    from jaxgrasp._src import hull
    from jaxgrasp._src.contact import object_wrenches
    from jaxgrasp._src.tolerances import ORIGIN_FACET_TOL

    table = object_wrenches(knight, jg.ContactModel(4, mu=0.2, cone_edges=8))
    rng = np.random.default_rng(3)
    repeats = 0
    for _ in range(5):
        s = table[rng.choice(knight.n_points, 3, replace=False)].reshape(-1, 6)
        normals, u = hull.cone_facets(s)
        assert u is None
        eq = ConvexHull(np.vstack([s, np.zeros(6)])).equations
        rows = eq[np.abs(eq[:, -1]) < ORIGIN_FACET_TOL, :-1]
        want = np.unique(np.round(rows, 12), axis=0)
        np.testing.assert_array_equal(np.unique(np.round(normals, 12), axis=0), want)
        assert len(normals) == len(want)  # each once
        assert np.max(s @ normals.T) < 1e-9  # S on the inner side of each
        repeats += len(rows) - len(want)
    assert repeats > 0  # Qhull's list had repeats to drop


@pytest.mark.parametrize("fingers,mu", [(4, 0.2), (3, 0.5), (8, 0.0)])
def test_cone_classification_is_numpys_on_every_point(knight, fingers, mu):
    # The kernel screens every point (a few facets; with three fingers also which side of H0
    # its wrenches lie on) and tests exactly only those that pass: the masks must be those of
    # the plain test of all.
    from jaxgrasp._src import alg1, hull
    from jaxgrasp._src.contact import object_wrenches
    from jaxgrasp._src.sizes import CONE_SCREEN_FACETS

    model = jg.ContactModel(fingers, mu=mu, cone_edges=8 if mu else 1)
    rng = np.random.default_rng(fingers)
    with jax.enable_x64(True):
        table = object_wrenches(knight, model)
        tried = 0
        while tried < 3:
            base = rng.choice(knight.n_points, fingers - 1, replace=False)
            facets = hull.cone_facets(table[base].reshape(-1, 6))
            if facets is None or len(facets[0]) == 0:
                continue
            normals, u = facets
            assert (u is not None) == (fingers == 3)
            if u is None and mu:
                assert len(normals) > CONE_SCREEN_FACETS  # the screen runs
            c1, c2_any, c2_all, unsure = numpy_cone_classes(table, base, normals, u)
            assert unsure.mean() < 0.01
            for mode, c2 in (("any", c2_any), ("all", c2_all)):
                k1, k2 = alg1.classify_against_cone(knight, model, base, mode)
                sure = ~unsure
                np.testing.assert_array_equal(k1[sure], c1[sure])
                np.testing.assert_array_equal(k2[sure], c2[sure])
            assert c2_any.any() or c1[~np.isin(np.arange(len(c1)), base)].any()
            tried += 1


@pytest.mark.parametrize("fingers,mu,edges", [(4, 0.2, 8), (4, 0.5, 5), (8, 0.0, 1)])
def test_cone_screen_keeps_every_point_the_exact_test_keeps(knight, fingers, mu, edges):
    """The compiled screen (float32, on the polygon form that contact.polygon_wrenches builds
    from points and normals) is NumPy's float64 screen against the same few facets, but for
    points within its rounding of a threshold, and it keeps every point that the test against
    all the facets puts in C1 or C2."""
    from jaxgrasp._src import cone_screen, hull
    from jaxgrasp._src.contact import object_wrenches, polygon_wrenches
    from jaxgrasp._src.sizes import CONE_SCREEN_FACETS
    from jaxgrasp._src.tolerances import CLASSIFY_TOL, CONE_SCREEN_SLACK

    model = jg.ContactModel(fingers, mu=mu, cone_edges=max(edges, 3))
    table = object_wrenches(knight, model)
    assert table.shape[1] == edges
    o, a, b = np.moveaxis(
        polygon_wrenches(knight.points, knight.normals, knight.center, knight.torque_scale, model),
        1,
        0,
    )
    theta = 2 * np.pi * np.arange(edges) / edges
    rebuilt = o[:, None] + np.cos(theta)[:, None] * a[:, None] + np.sin(theta)[:, None] * b[:, None]
    np.testing.assert_allclose(rebuilt, table, rtol=0, atol=1e-12)
    form = cone_screen.screen_form(knight, model)
    rng = np.random.default_rng(edges)
    screened, dropped = 0, 0
    while screened < 3:
        base = rng.choice(knight.n_points, fingers - 1, replace=False)
        facets = hull.cone_facets(table[base].reshape(-1, 6))
        if facets is None or len(facets[0]) == 0:
            continue
        normals = facets[0]  # (seven frictionless contacts' cone has fewer facets than a screen)
        few = normals[np.linspace(0, len(normals) - 1, CONE_SCREEN_FACETS).astype(np.int64)]
        kept = cone_screen.screen(form, few)
        d = table @ few.T  # (N, m, F)
        slack = CONE_SCREEN_SLACK + form.rounding
        inside = d.max(axis=(1, 2)) - CLASSIFY_TOL
        beyond = d.min(axis=2).max(axis=1) - CLASSIFY_TOL
        want = (inside < slack) | (beyond > -slack)
        sure = (np.abs(inside - slack) > form.rounding) & (np.abs(beyond + slack) > form.rounding)

        np.testing.assert_array_equal(kept[sure], want[sure])
        c1, c2_any, _, unsure = numpy_cone_classes(table, base, normals, None)
        assert not np.any((c1 | c2_any) & ~unsure & ~kept)
        dropped += int(np.sum(~kept))
        screened += 1
    assert dropped > 0  # the screen left some points out


@pytest.mark.parametrize("fingers,mu,edges", [(4, 0.2, 8), (5, 0.5, 5), (8, 0.0, 1)])
def test_cone_classes_in_float32_are_numpys_where_sure(knight, fingers, mu, edges):
    """cone_screen.classes against every facet of cone(S), in float32: where it says sure,
    NumPy's float64 masks (C1, C2 any, C2 all); every point whose float64 deciding value lies
    within half its margin of the tolerance (S's own points among them) is left unsure, for the
    exact test; and few are."""
    from jaxgrasp._src import cone_screen, hull
    from jaxgrasp._src.contact import object_wrenches
    from jaxgrasp._src.tolerances import CLASSIFY_TOL

    model = jg.ContactModel(fingers, mu=mu, cone_edges=max(edges, 3))
    table = object_wrenches(knight, model)
    form = cone_screen.screen_form(knight, model)
    rng = np.random.default_rng(fingers + edges)
    rows = np.arange(knight.n_points)
    tried = 0
    while tried < 3:
        base = rng.choice(knight.n_points, fingers - 1, replace=False)
        facets = hull.cone_facets(table[base].reshape(-1, 6))
        if facets is None or len(facets[0]) == 0 or facets[1] is not None:
            continue
        normals = facets[0]
        c1, c2_any, c2_all, sure = cone_screen.classes(form, normals, rows)
        d = table @ normals.T  # (N, m, F)
        values = [d.max(axis=(1, 2)), d.min(axis=2).max(axis=1), d.min(axis=(1, 2))]
        for got, value in zip((c1, c2_any, c2_all), values):
            want = value < CLASSIFY_TOL if got is c1 else value > CLASSIFY_TOL
            np.testing.assert_array_equal(got[sure], want[sure])
        near = np.any([np.abs(v - CLASSIFY_TOL) < form.rounding / 2 for v in values], axis=0)
        assert near[base].all() and not np.any(near & sure)
        assert np.mean(~sure) < 0.01
        tried += 1


@pytest.mark.parametrize("block", [37, 4096, 10**9])
def test_screen_form_is_the_float32_polygon_form_of_every_point(knight, monkeypatch, block):
    """screen_form, built block by block: each point's (o, a, b) from polygon_wrenches over all
    points at once, rounded to float32, along the columns, the last point repeated to whole
    steps of LANES, and the rounding F32_BOUND_RTOL of the largest |o| + |a| + |b|."""
    from jaxgrasp._src import cone_screen
    from jaxgrasp._src.contact import polygon_wrenches
    from jaxgrasp._src.tolerances import F32_BOUND_RTOL

    monkeypatch.setattr(cone_screen, "WRENCH_BLOCK", block)
    model = jg.ContactModel(4, mu=0.3, cone_edges=6)
    whole = polygon_wrenches(
        knight.points, knight.normals, knight.center, knight.torque_scale, model
    )  # (N, 3, 6)
    form = cone_screen.screen_form(knight, model)
    n = knight.n_points
    assert form.n_points == n and form.coordinates.shape == (18, n + (-n % cone_screen.LANES))
    assert form.coordinates.dtype == np.float32 and form.coordinates.flags.c_contiguous
    np.testing.assert_array_equal(
        form.coordinates[:, :n], whole.reshape(n, 18).T.astype(np.float32)
    )
    assert np.all(form.coordinates[:, n:] == form.coordinates[:, n - 1 : n])
    largest = np.max(np.linalg.norm(whole, axis=-1).sum(axis=-1))
    assert form.rounding == F32_BOUND_RTOL * largest


def test_the_replacement_kernel_draws_what_the_eager_fold_and_draw_did():
    """The host loop's replacement folds the iteration into its key inside one kernel (so that
    helpers get it compiled): the same point as folding eagerly and drawing, on 200 keys,
    masks and iterations."""
    from jaxgrasp._src import alg1

    rng = np.random.default_rng(0)
    with jax.enable_x64(True):
        for seed in range(200):
            key = np.asarray(alg1._split(np.asarray(alg1.restart_keys(seed, 0, 1))[0])[1])
            mask = jax.numpy.asarray(rng.random(3000) < rng.random())
            iteration = int(rng.integers(0, 200))
            eager = alg1._random_member(jax.random.fold_in(key, iteration), mask)
            assert int(alg1._replacement_jit(key, np.int64(iteration), mask)) == int(eager)
