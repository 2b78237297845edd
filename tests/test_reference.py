"""Tests of the NumPy/SciPy reference (tests/reference.py) against analytic cases, so that the tests
of jaxgrasp against it rest on something checked."""

import itertools

import numpy as np
import pytest
from reference import (
    contact_wrenches,
    ellipsoid_object,
    ref_best_single_swap,
    ref_closest_facets,
    ref_cone_edges,
    ref_cone_edges_ok,
    ref_force_closure_lp,
    ref_in_hull_lp,
    ref_neighbourhood_best,
    ref_quality,
    ref_wrenches,
    subsample_knight,
)

RTOL = 1e-12


def cross_polytope(d=6):
    """(2d, d) points {+-e_k}."""
    return np.vstack([np.eye(d), -np.eye(d)])


def regular_simplex(d=6):
    """(d+1, d) vertices of a regular simplex centred at 0 with circumradius 1 (inradius 1/d)."""
    X = np.eye(d + 1) - 1.0 / (d + 1)
    U, _, _ = np.linalg.svd(X)
    V = X @ U[:, :d]  # coordinates in the d-dim subspace orthogonal to (1, ..., 1)
    return V / np.linalg.norm(V[0])


def random_rotation(rng, d):
    Q, R = np.linalg.qr(rng.normal(size=(d, d)))
    return Q * np.sign(np.diag(R))


# ------------------------------------------------------------------------------------ ref_quality
def test_cross_polytope_quality():
    assert ref_quality(cross_polytope()) == pytest.approx(1 / np.sqrt(6), rel=RTOL)
    assert ref_force_closure_lp(cross_polytope())


def test_cross_polytope_all_64_facets_tie():
    facets = ref_closest_facets(cross_polytope())
    assert len(facets) == 64
    for f in facets:
        assert len(f.vertices) == 6
        assert f.distance == pytest.approx(1 / np.sqrt(6), rel=RTOL)
        assert np.allclose(np.abs(f.normal), 1 / np.sqrt(6))
        # one of +-e_k for every k
        assert sorted(f.vertices % 6) == list(range(6))


@pytest.mark.parametrize("t", [0.0, 0.3, 0.9])
def test_shifted_cross_polytope(t):
    # facet s . (x - t e1) = 1 / ... ; the nearest one (s_1 = -1) is at distance (1 - t) / sqrt(6)
    W = cross_polytope() + t * np.eye(6)[0]
    assert ref_quality(W) == pytest.approx((1 - t) / np.sqrt(6), rel=1e-11)
    assert ref_force_closure_lp(W)


@pytest.mark.parametrize("t", [1.0, 1.2, 3.0])
def test_origin_on_or_outside_gives_zero(t):
    W = cross_polytope() + t * np.eye(6)[0]
    assert ref_quality(W) == 0.0
    assert not ref_force_closure_lp(W)


def test_regular_simplex_inradius():
    V = regular_simplex()
    assert ref_quality(V) == pytest.approx(1 / 6, rel=1e-11)
    assert ref_force_closure_lp(V)
    facets = ref_closest_facets(V)
    assert len(facets) == 7 and all(len(f.vertices) == 6 for f in facets)


def test_hypercube_and_box():
    cube = np.array(list(itertools.product([-1.0, 1.0], repeat=6)))
    assert ref_quality(cube) == pytest.approx(1.0, rel=RTOL)
    a = np.array([1.0, 2.0, 0.5, 3.0, 0.7, 1.5])
    assert ref_quality(cube * a) == pytest.approx(0.5, rel=RTOL)
    f = ref_closest_facets(cube * a)
    # the two facets x_3 = +-0.5, non-simplicial (32 vertices each), each reported once
    assert len(f) == 2 and all(len(ff.vertices) == 32 for ff in f)
    assert sorted(np.round(ff.normal[2]) for ff in f) == [-1.0, 1.0]


def test_halfspace_set_gives_zero():
    rng = np.random.default_rng(1)
    W = rng.normal(size=(40, 6))
    W[:, 0] = np.abs(W[:, 0]) + 0.01
    assert ref_quality(W) == 0.0
    assert not ref_force_closure_lp(W)


def test_degenerate_rank5_gives_zero():
    W = np.vstack([np.eye(6)[:5], -np.eye(6)[:5], 0.3 * np.ones((1, 6)) * [1, 1, 1, 1, 1, 0]])
    assert ref_quality(W) == 0.0
    assert not ref_force_closure_lp(W)
    assert ref_quality(np.eye(6)) == 0.0  # fewer than 7 points


def test_simplex_matches_barycentric_formula():
    # independent of Qhull: M = [[v_k], [1]], rows (a_k, b_k) of M^-1; distance_k = b_k / |a_k|
    rng = np.random.default_rng(2)
    done = 0
    while done < 20:
        V = rng.normal(size=(7, 6))
        Minv = np.linalg.inv(np.vstack([V.T, np.ones(7)]))
        a, b = Minv[:, :6], Minv[:, 6]
        q = ref_quality(V)
        if np.all(b > 0):
            assert q == pytest.approx(np.min(b / np.linalg.norm(a, axis=1)), rel=1e-10)
            done += 1
        else:
            assert q == 0.0


@pytest.mark.parametrize("seed", range(4))
def test_invariances(seed):
    rng = np.random.default_rng(seed)
    W = rng.normal(size=(30, 6)) + 0.2 * rng.normal(size=6)
    q = ref_quality(W)
    assert q > 0
    assert ref_quality(W @ random_rotation(rng, 6).T) == pytest.approx(q, rel=1e-10)
    assert ref_quality(3.7 * W) == pytest.approx(3.7 * q, rel=1e-10)
    assert ref_quality(W[rng.permutation(30)]) == pytest.approx(q, rel=1e-10)


@pytest.mark.parametrize("seed", range(3))
def test_ball_of_radius_q_is_inside_and_no_larger(seed):
    # LP membership (no Qhull): points at 0.999 q in random directions are in CH(W); the point at
    # 1.001 q along the nearest facet's normal is not.
    rng = np.random.default_rng(seed)
    W = rng.normal(size=(25, 6)) + 0.3 * rng.normal(size=6)
    q = ref_quality(W)
    assert q > 0
    for _ in range(20):
        u = rng.normal(size=6)
        assert ref_in_hull_lp(W, 0.999 * q * u / np.linalg.norm(u))
    f = ref_closest_facets(W)[0]
    assert f.distance == pytest.approx(q, rel=1e-12)
    assert not ref_in_hull_lp(W, 1.001 * q * f.normal)
    # support function bound: q <= max_w u . w for every unit u
    U = rng.normal(size=(500, 6))
    U /= np.linalg.norm(U, axis=1, keepdims=True)
    assert np.all((W @ U.T).max(axis=0) >= q * (1 - 1e-12))


def test_lp_and_qhull_agree_on_random_sets():
    rng = np.random.default_rng(3)
    n_fc = n_not = 0
    for trial in range(80):
        k = rng.integers(7, 30)
        W = rng.normal(size=(k, 6)) + rng.uniform(0, 1.5) * rng.normal(size=6)
        q = ref_quality(W)
        if 0 < q < 1e-6:
            continue  # too close to call
        lp = ref_force_closure_lp(W)
        assert lp == (q > 0), (trial, q)
        n_fc += lp
        n_not += not lp
    assert n_fc >= 10 and n_not >= 10


# ------------------------------------------------------------------------------ wrenches and cones
def test_ref_wrenches_formula():
    rng = np.random.default_rng(4)
    p = rng.normal(size=(3, 3))
    e = rng.normal(size=(3, 2, 3))
    e /= np.linalg.norm(e, axis=-1, keepdims=True)
    c = rng.normal(size=3)
    W = ref_wrenches(p, e, c, 2.5)
    assert W.shape == (6, 6)
    for i, j in itertools.product(range(3), range(2)):
        w = W[i * 2 + j]
        assert np.allclose(w[:3], e[i, j])
        assert np.allclose(w[3:], np.cross(p[i] - c, e[i, j]) / 2.5)
        assert abs(w[:3] @ w[3:]) < 1e-12


@pytest.mark.parametrize("mu,m", [(0.0, 1), (0.2, 8), (0.5, 4), (1.0, 3)])
def test_cone_edges_ok(mu, m):
    rng = np.random.default_rng(5)
    n = rng.normal(size=(20, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    E = ref_cone_edges(n, mu, m)
    assert E.shape == (20, m, 3)
    assert ref_cone_edges_ok(n, E, mu)
    assert ref_cone_edges_ok(n, E[:, ::-1], mu)  # the other direction round the normal is fine
    if mu > 0:
        assert not ref_cone_edges_ok(n, ref_cone_edges(n, 1.1 * mu, m), mu)  # wrong angle
        assert not ref_cone_edges_ok(n, E * 1.01, mu)  # not unit
        if m >= 4:  # (with 3 edges, any order is one of the two directions)
            assert not ref_cone_edges_ok(n, E[:, np.r_[1, 0, 2:m]], mu)  # out of order
        assert not ref_cone_edges_ok(n, E[:, :1].repeat(m, axis=1), mu)  # all the same
    else:
        assert not ref_cone_edges_ok(n, -E, mu)
        assert not ref_cone_edges_ok(n, np.concatenate([E, E], axis=1), mu)


# ------------------------------------------------------------------------------------ objects
def test_ellipsoid_object():
    p, n, c = ellipsoid_object(150, seed=0)
    assert p.shape == n.shape == (150, 3)
    assert np.allclose(np.sum((p / [1.0, 0.7, 0.45]) ** 2, axis=1), 1.0)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    assert np.all(np.einsum("ij,ij->i", n, p - c) < 0)  # inward
    p2, _, _ = ellipsoid_object(150, seed=1)
    assert not np.allclose(p, p2)


def test_subsample_knight():
    p, n, c = subsample_knight(24)
    assert p.shape == n.shape == (198, 3)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    full_p, full_n, _ = subsample_knight(1)
    assert len(full_p) == 4750 and np.allclose(full_p[::24], p) and np.allclose(full_n[::24], n)
    # inward: by the divergence theorem, sum_i area_i (n_i . p_i) = -3 * volume for inward normals
    import trimesh
    from reference import KNIGHT_STL

    mesh = trimesh.load(str(KNIGHT_STL), force="mesh")
    flux = np.sum(mesh.area_faces * np.einsum("ij,ij->i", full_n, full_p - c))
    assert flux == pytest.approx(-3 * mesh.volume, rel=1e-9)


# --------------------------------------------------------------------------- neighbourhood search
def _fc_grasp(table, n, rng):
    """A random FC grasp of n contacts (by rejection)."""
    N = table.shape[0]
    for _ in range(20000):
        g = rng.choice(N, n, replace=False)
        if ref_quality(table[g].reshape(-1, 6)) > 0:
            return g
    raise RuntimeError("no FC grasp found")


@pytest.mark.parametrize("mu,m,n", [(0.0, 1, 7), (0.5, 4, 3)])
def test_neighbourhood_misses_no_improving_swap(mu, m, n):
    # A swap that keeps every vertex of F_Q, or brings no wrench beyond H_Q, leaves H_Q supporting
    # the hull, so it cannot beat Q: the best improving single swap lies in the neighbourhood.
    p, nr, c = ellipsoid_object(40, seed=3)
    table = contact_wrenches(p, nr, c, 1.0, mu, m)
    rng = np.random.default_rng(6)
    improved = 0
    for _ in range(3):
        g = _fc_grasp(table, n, rng)
        nb = ref_neighbourhood_best(table, g, np.arange(len(p)))
        assert nb.current == pytest.approx(ref_quality(table[g].reshape(-1, 6)))
        q_all, _ = ref_best_single_swap(table, g, np.arange(len(p)))
        assert nb.quality <= q_all * (1 + 1e-12)
        if q_all > nb.current * (1 + 1e-9):
            assert nb.quality == pytest.approx(q_all, rel=1e-12)
            assert ref_quality(table[nb.grasp].reshape(-1, 6)) == pytest.approx(nb.quality)
            assert len(set(nb.grasp)) == n and len(set(nb.grasp) - set(g)) == 1
            improved += 1
        else:
            assert nb.quality <= nb.current * (1 + 1e-9)
    assert improved >= 1
