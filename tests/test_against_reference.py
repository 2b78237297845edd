"""jaxgrasp against the independent NumPy/SciPy reference (tests/reference.py).

Qualities are compared with Qhull's largest ball, force closure with an LP, Algorithm 1's C2 with
the LP and with the closed-form cone coordinates, Algorithm 2's local optimality with a brute-force
search of the paper's neighbourhood; invariances under rigid motion, scaling and contact order.
"""

import numpy as np
import pytest
import trimesh
from reference import (
    KNIGHT_STL,
    default_torque_scale,
    ellipsoid_object,
    ref_cone_edges_ok,
    ref_force_closure_lp,
    ref_neighbourhood_best,
    ref_quality,
    ref_wrenches,
    subsample_knight,
)

import jaxgrasp as jg
from jaxgrasp._src import quality as quality_module
from jaxgrasp._src.best_completion import best_completion
from jaxgrasp._src.contact import object_wrenches
from jaxgrasp._src.results import completion_grasps

QRTOL = 1e-9  # qualities agree to this relative tolerance

FRICTIONLESS = dict(fingers=7, mu=0.0)
KNIGHT_FRICTION = dict(fingers=4, mu=0.2, cone_edges=8)


# ------------------------------------------------------------------------------------------ helpers
def table(obj, model):
    """(N, m, 6) reference wrenches of every point of obj, with jaxgrasp's cone edges (whose
    convention is checked by test_cone_edges)."""
    N = len(obj.points)
    E = np.asarray(jg.force_directions(obj, model, np.arange(N)))
    return ref_wrenches(obj.points, E, obj.center, obj.torque_scale).reshape(N, E.shape[1], 6)


def assert_quality_close(actual, expected, what=""):
    np.testing.assert_allclose(
        np.asarray(actual, float), np.asarray(expected, float), rtol=QRTOL, atol=1e-15, err_msg=what
    )


def history_rows(opt):
    """List of 1-D arrays: the non-NaN quality history of each row (NaN padding only at the end)."""
    rows = []
    for h in np.asarray(opt.history, float):
        valid = ~np.isnan(h)
        k = int(valid.sum())
        assert np.all(valid[:k]) and not np.any(valid[k:]), f"NaN inside a history: {h}"
        rows.append(h[:k])
    return rows


def check_optimize_result(tab, model, opt, initial, max_iter):
    """Contract checks of an optimize result (an OptResult of R rows) from FC grasps initial (R, n),
    with tab (N, m, 6) the reference wrenches of every point."""
    for r, h in enumerate(history_rows(opt)):
        g, q, q0 = opt.grasps[r], float(opt.quality[r]), float(opt.initial_quality[r])
        assert len(set(g.tolist())) == model.fingers
        W = tab[g].reshape(-1, 6)
        assert ref_force_closure_lp(W), f"row {r}: optimised grasp {g} is not FC by the LP"
        assert_quality_close(q, ref_quality(W), f"row {r}: quality vs Qhull")
        assert_quality_close(q0, ref_quality(tab[initial[r]].reshape(-1, 6)), f"row {r}: initial")
        assert len(h) >= 1 and len(h) == int(opt.iterations[r]) + 1, (h, opt.iterations[r])
        assert h[0] == pytest.approx(q0, rel=1e-12) and h[-1] == pytest.approx(q, rel=1e-12)
        assert np.all(np.diff(h) >= 0), f"row {r}: quality decreased: {h}"
        assert q >= q0
        assert int(opt.iterations[r]) <= max_iter


# ------------------------------------------------------------------------------------------ objects
@pytest.fixture(scope="module")
def ellipsoid():
    return jg.GraspObject.from_points(*ellipsoid_object(150, seed=0))


@pytest.fixture(scope="module")
def knight_small():
    return jg.GraspObject.from_points(*subsample_knight(24))


@pytest.fixture(scope="module")
def knight_synth_frictionless(knight):
    model = jg.ContactModel(**FRICTIONLESS)
    return model, jg.synthesize(knight, model, restarts=6, seed=0, initial="random")


@pytest.fixture(scope="module")
def knight_synth_frictional(knight):
    model = jg.ContactModel(**KNIGHT_FRICTION)
    return model, jg.synthesize(knight, model, restarts=4, seed=0, initial="random")


def test_knight_conventions(knight):
    mesh = trimesh.load(str(KNIGHT_STL), force="mesh")
    p, n, c = subsample_knight(1)
    assert knight.points.shape == (4750, 3)
    np.testing.assert_allclose(knight.points, p, atol=1e-9)
    np.testing.assert_allclose(knight.normals, n, atol=1e-9)
    np.testing.assert_allclose(knight.center, mesh.center_mass, atol=1e-9)
    assert knight.torque_scale == pytest.approx(default_torque_scale(p, c), rel=1e-12)
    e = jg.GraspObject.from_points(*ellipsoid_object(50, seed=2))
    assert e.torque_scale == pytest.approx(default_torque_scale(e.points, e.center), rel=1e-12)


@pytest.mark.parametrize("mu,m", [(0.0, 8), (0.2, 8), (0.5, 4), (0.3, 5)])
def test_cone_edges(knight, mu, m):
    model = jg.ContactModel(fingers=7 if mu == 0 else 4, mu=mu, cone_edges=m)
    idx = np.random.default_rng(0).choice(len(knight.points), 60, replace=False)
    E = np.asarray(jg.force_directions(knight, model, idx))
    assert E.shape == (60, 1 if mu == 0 else m, 3)
    assert ref_cone_edges_ok(knight.normals[idx], E, mu)


@pytest.mark.parametrize("params", [FRICTIONLESS, KNIGHT_FRICTION], ids=["frictionless", "mu0.2"])
def test_wrenches_quality_fc_on_random_grasps(knight, params):
    model = jg.ContactModel(**params)
    rng = np.random.default_rng(1)
    n = model.fingers
    G = np.stack([rng.choice(len(knight.points), n, replace=False) for _ in range(40)])
    q = np.asarray(jg.quality(knight, model, G))
    fc = np.asarray(jg.is_force_closure(knight, model, G))
    assert q.shape == fc.shape == (40,)
    for g, qg, fcg in zip(G, q, fc):
        W = ref_wrenches(
            knight.points[g],
            jg.force_directions(knight, model, g),
            knight.center,
            knight.torque_scale,
        )
        np.testing.assert_allclose(jg.grasp_wrenches(knight, model, g), W, rtol=0, atol=1e-12)
        qr = ref_quality(W)
        if 0 < qr < 1e-9:
            continue  # too close to the boundary to call
        assert_quality_close(qg, qr, f"grasp {g}")
        assert bool(fcg) == ref_force_closure_lp(W) == (qr > 0), f"grasp {g}"


@pytest.mark.parametrize("source", ["box", "knight"])
@pytest.mark.parametrize("params", [FRICTIONLESS, KNIGHT_FRICTION], ids=["frictionless", "mu0.2"])
def test_batch_quality_on_fc_and_random_grasps(source, params):
    """jg.quality's batched kernels (the unrolled 7x7 elimination; the separating-direction
    shortcut) against one Qhull hull per grasp, on many FC grasps (Algorithm 1 bases with each
    of their completions) and random ones; the box has exact zeros and coplanar contacts."""
    obj, model = jg.load_object(source), jg.ContactModel(**params)
    tab = table(obj, model)
    rng = np.random.default_rng(5)
    fc = jg.find_fc_grasps(obj, model, restarts=16 if model.simplex else 4, seed=0)
    picked = [
        completion_grasps(fc.bases[r], rng.choice(c, min(100, len(c)), replace=False))
        for r, c in enumerate(fc.completions)
        if fc.found[r]
    ]
    randoms = [rng.choice(obj.n_points, model.fingers, replace=False) for _ in range(150)]
    grasps = np.concatenate([*picked, np.array(randoms)])
    q = jg.quality(obj, model, grasps)
    expected = np.array([ref_quality(tab[g].reshape(-1, 6)) for g in grasps])
    callable_ = ~((expected > 0) & (expected < 1e-9))  # too close to the boundary to call
    assert np.sum(expected > 0) >= 40
    assert_quality_close(q[callable_], expected[callable_], f"{source}")


# ------------------------------------------------------------ 1: every reported FC grasp is FC
@pytest.mark.parametrize("which", ["frictionless", "frictional"])
def test_reported_grasps_are_fc(request, knight, which):
    model, res = request.getfixturevalue(f"knight_synth_{which}")
    tab = table(knight, model)
    fc, opt = res.fc, res.opt
    assert fc.found.any(), fc.status
    for r in np.flatnonzero(fc.found):
        g = fc.grasps[r]
        assert fc.status[r] == "found"
        W = tab[g].reshape(-1, 6)
        assert ref_force_closure_lp(W), f"restart {r}: Algorithm 1 grasp {g} not FC"
        assert_quality_close(jg.quality(knight, model, g), ref_quality(W), f"restart {r}")
        # the grasp is the final base S plus one point of C2
        extra = set(g.tolist()) - set(fc.bases[r].tolist())
        assert len(extra) == 1 and extra <= set(fc.completions[r].tolist())
    for r in np.flatnonzero(~fc.found):
        assert np.all(fc.grasps[r] == -1)
    found = np.flatnonzero(fc.found)
    assert np.all(opt.grasps[~fc.found] == -1) and np.all(opt.quality[~fc.found] == 0)
    opt_found = type(opt)(*(np.asarray(x)[found] for x in opt))  # the rows that had a grasp
    check_optimize_result(tab, model, opt_found, fc.grasps[found], 200)
    # optimize called directly from the same initial grasps, other strategy
    opt2 = jg.optimize(knight, model, fc.grasps[found], strategy="first", max_iter=200)
    check_optimize_result(tab, model, opt2, fc.grasps[found], 200)


# ----------------------------------------------------------------------------- 2: Algorithm 1's C2
def test_alg1_frictionless_completions(knight):
    model = jg.ContactModel(**FRICTIONLESS)
    tab = table(knight, model)
    fc = jg.find_fc_grasps(knight, model, restarts=6, seed=1)
    rng = np.random.default_rng(2)
    N = len(knight.points)
    checked = 0
    for r in np.flatnonzero(fc.found):
        S = fc.bases[r]
        C2 = np.asarray(fc.completions[r])
        assert len(C2) >= 1 and len(set(S.tolist())) == 6 and not set(C2) & set(S)
        for c in C2:
            assert ref_force_closure_lp(tab[np.r_[S, c]].reshape(-1, 6)), f"restart {r}: {c}"
        others = np.setdiff1d(np.arange(N), np.r_[S, C2])
        for c in rng.choice(others, min(50, len(others)), replace=False):
            assert not ref_force_closure_lp(tab[np.r_[S, c]].reshape(-1, 6)), f"restart {r}: {c}"
        # closed form: w in C2 <=> all cone coordinates lambda = S^-1 w < 0 (away from the boundary)
        lam = np.linalg.solve(tab[S, 0].T, tab[:, 0].T).T  # (N, 6)
        inside = np.flatnonzero(np.all(lam < -1e-7, axis=1))
        outside = np.flatnonzero(np.any(lam > 1e-7, axis=1))
        assert set(inside) <= set(C2) and not set(outside) & set(C2), f"restart {r}"
        checked += 1
    assert checked >= 1


def test_alg1_frictional_modes(knight):
    model = jg.ContactModel(**KNIGHT_FRICTION)
    tab = table(knight, model)
    # seed 0: restart 0 finds an "all" completion in its first S, so both modes share S
    fa = jg.find_fc_grasps(knight, model, restarts=4, seed=0, mode="any")
    fl = jg.find_fc_grasps(knight, model, restarts=4, seed=0, mode="all")
    rng = np.random.default_rng(3)
    compared = 0
    for r in range(4):
        if fa.found[r] and fl.found[r] and set(fa.bases[r].tolist()) == set(fl.bases[r].tolist()):
            assert set(fl.completions[r].tolist()) <= set(fa.completions[r].tolist()), (
                f"restart {r}"
            )
            compared += 1
        if fl.found[r] and fl.iterations[r] == 0:  # the first S had an "all" completion
            assert fa.found[r] and fa.iterations[r] == 0
        for res, mode in ((fa, "any"), (fl, "all")):
            if not res.found[r]:
                continue
            S_w = tab[res.bases[r]].reshape(-1, 6)
            C2 = np.asarray(res.completions[r])
            for c in rng.choice(C2, min(15, len(C2)), replace=False):
                assert ref_force_closure_lp(np.vstack([S_w, tab[c]])), f"{mode} {r}: {c}"
                single = [ref_force_closure_lp(np.vstack([S_w, w[None]])) for w in tab[c]]
                assert any(single) if mode == "any" else all(single), (mode, r, c, single)
            if mode == "any":  # a point outside C2: none of its wrenches completes S alone
                others = np.setdiff1d(np.arange(len(tab)), np.r_[res.bases[r], C2])
                for c in rng.choice(others, min(15, len(others)), replace=False):
                    assert not any(ref_force_closure_lp(np.vstack([S_w, w[None]])) for w in tab[c])
    assert compared >= 1


def test_alg1_three_frictional_fingers(ellipsoid):
    # Two contacts' wrenches all lie in one hyperplane H0 (zero moment about the line through them),
    # so cone(S) is flat. A contact completes S when two of its wrenches w_i, w_j (on opposite sides
    # of H0) make S + {w_i, w_j} FC: mode "any" for some such pair, "all" for every one.
    model = jg.ContactModel(fingers=3, mu=0.5, cone_edges=4)
    tab = table(ellipsoid, model)
    m = tab.shape[1]
    pairs = [(i, j) for i in range(m) for j in range(i + 1, m)]
    rng = np.random.default_rng(7)
    res = {
        mode: jg.find_fc_grasps(ellipsoid, model, restarts=3, seed=0, mode=mode)
        for mode in ("any", "all")
    }
    for mode, fc in res.items():
        assert fc.found.any(), (mode, fc.status)
        for r in np.flatnonzero(fc.found):
            S_w = tab[fc.bases[r]].reshape(-1, 6)
            u = np.linalg.svd(S_w)[2][-1]  # normal of H0
            assert np.abs(S_w @ u).max() < 1e-9
            C2 = np.asarray(fc.completions[r])
            others = np.setdiff1d(np.arange(len(tab)), np.r_[fc.bases[r], C2])
            for c in rng.choice(C2, min(10, len(C2)), replace=False):
                assert ref_force_closure_lp(np.vstack([S_w, tab[c]])), f"{mode} {r}: {c}"
                side = tab[c] @ u
                opposite = [(i, j) for i, j in pairs if side[i] * side[j] < 0]
                ok = [ref_force_closure_lp(np.vstack([S_w, tab[c, [i, j]]])) for i, j in opposite]
                assert any(ok) if mode == "any" else (ok and all(ok)), (mode, r, c, side, ok)
            if mode == "any":
                for c in rng.choice(others, min(15, len(others)), replace=False):
                    assert not any(
                        ref_force_closure_lp(np.vstack([S_w, tab[c, [i, j]]])) for i, j in pairs
                    ), f"{r}: point {c} completes S but is not in C2"
    fa, fl = res["any"], res["all"]
    compared = 0
    for r in np.flatnonzero(fa.found & fl.found):
        if set(fa.bases[r].tolist()) == set(fl.bases[r].tolist()):
            assert set(fl.completions[r].tolist()) <= set(fa.completions[r].tolist())
            compared += 1
    assert compared >= 1  # the modes' bases coincided somewhere, so the subset was checked


# ------------------------------------------------------------- 4/5: Algorithm 2, local optimality
# (object, contact model, source of the initial FC grasps: Algorithm 1, or random FC grasps found
# by rejection with the reference LP, which need not resemble Algorithm 1's).
CASES = [
    ("ellipsoid", FRICTIONLESS, "alg1"),
    ("ellipsoid", dict(fingers=4, mu=0.5, cone_edges=4), "alg1"),
    ("ellipsoid", dict(fingers=3, mu=0.5, cone_edges=4), "alg1"),
    ("knight_small", FRICTIONLESS, "alg1"),
    ("knight_small", dict(fingers=4, mu=0.5, cone_edges=4), "alg1"),
    ("knight_small", dict(fingers=3, mu=0.5, cone_edges=4), "random"),
]
CASE_IDS = [f"{o}-{p['fingers']}f-{s}" for o, p, s in CASES]


def initial_grasps(obj, model, tab, source, seed):
    """(k, n) FC initial grasps: from Algorithm 1 (3 restarts), or 3 random FC grasps (LP)."""
    if source == "alg1":
        fc = jg.find_fc_grasps(obj, model, restarts=3, seed=seed)
        assert fc.found.any(), fc.status
        return fc.grasps[fc.found]
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < 3:
        g = rng.choice(len(obj.points), model.fingers, replace=False)
        if ref_force_closure_lp(tab[g].reshape(-1, 6)) and ref_quality(tab[g].reshape(-1, 6)) > 0:
            out.append(g)
    return np.array(out)


@pytest.mark.parametrize("strategy", ["best", "first"])
@pytest.mark.parametrize("name,params,source", CASES, ids=CASE_IDS)
def test_alg2_local_optimum(request, name, params, source, strategy):
    obj = request.getfixturevalue(name)
    model = jg.ContactModel(**params)
    tab = table(obj, model)
    N = len(obj.points)
    init = initial_grasps(obj, model, tab, source, seed=0)
    opt = jg.optimize(obj, model, init, strategy=strategy, max_iter=200)
    check_optimize_result(tab, model, opt, init, 200)
    for r in range(len(init)):
        assert opt.iterations[r] < 200, "stopped by max_iter: local optimality not reached"
        nb = ref_neighbourhood_best(tab, opt.grasps[r], np.arange(N))
        assert_quality_close(nb.current, opt.quality[r])
        assert nb.quality <= opt.quality[r] * (1 + 1e-9), (
            f"row {r}: neighbour {nb.grasp} has quality {nb.quality} > final {opt.quality[r]}"
        )


@pytest.mark.parametrize("name,params,source", CASES, ids=CASE_IDS)
def test_alg2_best_step_is_neighbourhood_best(request, name, params, source):
    obj = request.getfixturevalue(name)
    model = jg.ContactModel(**params)
    tab = table(obj, model)
    init = initial_grasps(obj, model, tab, source, seed=4)
    opt = jg.optimize(obj, model, init, strategy="best", max_iter=1)
    improved = 0
    for r, g in enumerate(init):
        nb = ref_neighbourhood_best(tab, g, np.arange(len(obj.points)))
        assert opt.iterations[r] <= 1
        if nb.quality > nb.current * (1 + 1e-9):
            assert_quality_close(opt.quality[r], nb.quality, f"row {r}: best step vs brute force")
            assert len(set(opt.grasps[r].tolist()) - set(g.tolist())) == 1
            improved += 1
        else:
            assert_quality_close(opt.quality[r], nb.current, f"row {r}: no improving neighbour")
    assert improved >= 1


# -------------------------------------------------------------------------------- 7: invariances
def _rotation(rng):
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(R))
    return Q if np.linalg.det(Q) > 0 else -Q


def _fc_grasps(fc, per_restart=8):
    """(k, n) FC grasps: each restart's base with several of its completions."""
    found = np.flatnonzero(fc.found)
    return np.concatenate(
        [completion_grasps(fc.bases[r], fc.completions[r][:per_restart]) for r in found]
    )


@pytest.mark.parametrize("which", ["frictionless", "frictional"])
def test_invariances(request, knight, which):
    model, res = request.getfixturevalue(f"knight_synth_{which}")
    G = _fc_grasps(res.fc)
    G = np.vstack([G, res.opt.grasps[np.asarray(res.opt.quality) > 0]])
    q = np.asarray(jg.quality(knight, model, G))
    assert np.all(q > 0)
    p, n, c = knight.points, knight.normals, knight.center
    rng = np.random.default_rng(5)
    t = rng.normal(size=3) * 50
    moved = {
        "same": jg.GraspObject.from_points(p, n, c),
        "translated": jg.GraspObject.from_points(p + t, n, c + t),
        "scaled": jg.GraspObject.from_points(2.5 * p, n, 2.5 * c),
        "shrunk": jg.GraspObject.from_points(0.01 * p + t, n, 0.01 * c + t),
    }
    if which == "frictionless":  # cone edges depend on a tangent basis, so only without friction
        R = _rotation(rng)
        moved["rigid"] = jg.GraspObject.from_points(p @ R.T + t, n @ R.T, c @ R.T + t)
    for key, obj in moved.items():
        assert_quality_close(jg.quality(obj, model, G), q, key)
    perm = rng.permutation(model.fingers)
    assert_quality_close(jg.quality(knight, model, G[:, perm]), q, "permuted contacts")
    assert_quality_close(jg.quality(knight, model, G[:, ::-1]), q, "reversed contacts")


@pytest.mark.parametrize("fingers,mu", [(3, 0.5), (4, 0.2)])
def test_frictional_qualities_from_the_grasps_own_contacts_are_the_full_tables(knight, fingers, mu):
    """Without a table, grasp_qualities builds the wrenches of the contacts its grasps use only;
    the qualities are those of every point's table bit for bit, rows of -1 included (0), and a
    contact shared by several grasps is the same row for each."""
    model = jg.ContactModel(fingers=fingers, mu=mu, cone_edges=8)
    rng = np.random.default_rng(7)
    pool = rng.choice(knight.n_points, 12, replace=False)  # few contacts: many shared
    grasps = np.stack([rng.choice(pool, fingers, replace=False) for _ in range(60)])
    fc = jg.find_fc_grasps(knight, model, restarts=4, seed=1)
    grasps = np.concatenate([grasps, fc.grasps[fc.found]])
    grasps[::7] = -1
    every_point = object_wrenches(knight, model)
    full = quality_module.grasp_qualities(knight, model, grasps, every_point)
    own = quality_module.grasp_qualities(knight, model, grasps)
    assert np.array_equal(own, full)
    assert np.all(own[::7] == 0) and np.sum(own > 0) >= 4


@pytest.mark.parametrize(
    "source,fingers,mu", [("box", 3, 0.5), ("box", 4, 1.0), ("knight", 3, 0.5), ("knight", 4, 0.2)]
)
def test_best_completion_is_the_best_of_every_completions_hull(source, fingers, mu):
    """best_completion gives a hull to few completions, the others cut by their bounds: the
    completion it picks is np.argmax over every completion's jg.quality (the first of equal
    ones, bit for bit: the box's ties included), and Qhull's quality of it is the largest of
    Qhull's over every completion."""
    obj = jg.load_object(source)
    model = jg.ContactModel(fingers=fingers, mu=mu, cone_edges=8)
    fc = jg.find_fc_grasps(obj, model, restarts=3, seed=4)
    every = table(obj, model)
    for r in np.flatnonzero(fc.found):
        options = completion_grasps(fc.bases[r], fc.completions[r])
        pick = best_completion(obj, model, fc.bases[r], fc.completions[r])
        assert pick == np.argmax(jg.quality(obj, model, options))
        expected = np.array([ref_quality(every[g].reshape(-1, 6)) for g in options])
        assert_quality_close(expected[pick], expected.max(), f"{source} restart {r}")
