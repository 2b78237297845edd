"""`polygon_facets.three_contact_facets` (the hull of three frictional contacts' wrenches by
enumerating the faces a facet can meet) against SciPy's merged Qhull hull of the same points, on
the knight's wrenches and on random polygons; None where the wrenches are not of that form; and
frictional Algorithm 2, whose bound directions it gives, unchanged by it."""

import jax
import numpy as np
import pytest
import scipy.spatial

import jaxgrasp as jg
from jaxgrasp._src import alg2_hull, polygon_facets
from jaxgrasp._src.contact import object_wrenches


def qhull_normals(points):
    """The merged hull's facet normals, each facet once (Qhull's triangulation repeats them)."""
    return np.unique(np.round(scipy.spatial.ConvexHull(points).equations[:, :6], 12), axis=0)


def assert_same_directions(got, want, atol=1e-9):
    """Every normal of one set within atol of a normal of the other."""
    distance = np.linalg.norm(got[:, None, :] - want[None, :, :], axis=-1)
    assert np.max(np.min(distance, axis=1)) < atol  # no facet Qhull does not have
    assert np.max(np.min(distance, axis=0)) < atol  # none of Qhull's missing


@pytest.mark.parametrize("edges", [3, 4, 8, 16])
def test_facets_are_the_merged_hulls_on_the_knights_wrenches(knight, edges):
    """The hulls without each contact of Algorithm 1's grasps (four fingers, μ 0.5)."""
    model = jg.ContactModel(4, mu=0.5, cone_edges=edges)
    table = object_wrenches(knight, model)
    grasps = jg.find_fc_grasps(knight, model, restarts=3, seed=3).grasps
    sets = np.stack([np.delete(table[g], j, axis=0) for g in grasps for j in range(4)])
    with jax.enable_x64(True):
        facets = polygon_facets.three_contact_facets(sets)
    for points, got in zip(sets, facets):
        assert got is not None
        np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, rtol=1e-12)
        assert_same_directions(got, qhull_normals(points.reshape(-1, 6)))


@pytest.mark.parametrize("edges", [3, 5, 8])
def test_facets_are_the_merged_hulls_on_random_polygons(edges):
    """Three random m-gons o + cos θ_j a + sin θ_j b in R^6, of sizes far from one."""
    rng = np.random.default_rng(edges)
    theta = 2 * np.pi * np.arange(edges) / edges
    g = np.stack([np.ones(edges), np.cos(theta), np.sin(theta)], axis=1)
    sets = np.stack([g @ (rng.normal(size=(3, 3, 6)) * [[[1.0], [0.3], [0.05]]]) for _ in range(6)])
    with jax.enable_x64(True):
        facets = polygon_facets.three_contact_facets(sets)
    for points, got in zip(sets, facets):
        assert_same_directions(got, qhull_normals(points.reshape(-1, 6)))


def test_sets_of_another_form_are_none():
    """Points that are not cone-edge polygons, and polygons within a hyperplane, are left to
    Qhull (None); the other sets of the same call are still answered."""
    rng = np.random.default_rng(0)
    theta = 2 * np.pi * np.arange(8) / 8
    g = np.stack([np.ones(8), np.cos(theta), np.sin(theta)], axis=1)
    good = g @ rng.normal(size=(3, 3, 6))
    flat = good.copy()
    flat[..., 5] = 0.0  # every wrench in the hyperplane x_6 = 0
    shuffled = good[:, rng.permutation(8)]  # the same points, not in the cone's order
    noise = rng.normal(size=(3, 8, 6))
    with jax.enable_x64(True):
        out = polygon_facets.three_contact_facets(np.stack([good, flat, shuffled, noise]))
    assert out[0] is not None and len(out[0]) > 0
    assert out[1] is None and out[2] is None and out[3] is None


@pytest.mark.parametrize("strategy", ["first", "best"])
def test_algorithm_2_takes_the_same_swaps_as_with_qhulls_rest_hulls(knight, strategy, monkeypatch):
    """The rest hulls' normals from polygon_facets or from Qhull are the same directions to
    rounding, so frictional Algorithm 2 takes the same swaps (grasps, histories bit for bit).
    "best" cannot change; "first" follows the exact bounds' order, which a difference in the
    last bit could reorder only between bounds equal to rounding: on these restarts it does
    not."""
    model = jg.ContactModel(4, mu=0.2, cone_edges=8)
    grasps = jg.find_fc_grasps(knight, model, restarts=6, seed=7).grasps
    calls = []
    real = alg2_hull.three_contact_facets

    def counted(sets):
        calls.append(len(sets))
        return real(sets)

    monkeypatch.setattr(alg2_hull, "three_contact_facets", counted)
    enumerated = jg.optimize(knight, model, grasps, strategy=strategy)
    assert len(calls) >= 6
    monkeypatch.setattr(alg2_hull, "three_contact_facets", lambda sets: [None] * len(sets))
    qhull = jg.optimize(knight, model, grasps, strategy=strategy)
    assert qhull.iterations.sum() >= 12
    np.testing.assert_array_equal(enumerated.grasps, qhull.grasps)
    np.testing.assert_array_equal(enumerated.history, qhull.history)


def assert_cone_facets(wrenches):
    """three_contact_cone_facets of one (3, m, 6) set against Qhull's (hull.cone_facets): the
    same unit normals, each once, every wrench on their inner side; empty together (the origin
    inside the wrenches' hull). Returns the number of facets."""
    from jaxgrasp._src import hull

    got = polygon_facets.three_contact_cone_facets(wrenches)
    want, u = hull.cone_facets(wrenches.reshape(-1, 6))
    assert u is None and got is not None
    assert (len(got) == 0) == (len(want) == 0)
    if len(got):
        np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, rtol=1e-12)
        assert np.max(wrenches.reshape(-1, 6) @ got.T) < 1e-9  # a_f·s <= 0 for s in S
        distance = np.linalg.norm(got[:, None, :] - got[None, :, :], axis=-1)
        assert np.min(distance + 10 * np.eye(len(got))) > 1e-9  # each facet once
        assert_same_directions(got, want)
    return len(got)


@pytest.mark.parametrize("edges", [3, 4, 8, 16])
def test_cone_facets_are_qhulls_on_the_knights_wrenches(knight, edges):
    """cone(S) of three of the knight's contacts (Algorithm 1's S with four fingers), random
    and from Algorithm 1's grasps: Qhull's facets through the origin."""
    model = jg.ContactModel(4, mu=0.5, cone_edges=edges)
    table = object_wrenches(knight, model)
    rng = np.random.default_rng(edges)
    bases = [rng.choice(knight.n_points, 3, replace=False) for _ in range(40)]
    bases += [g[:3] for g in jg.find_fc_grasps(knight, model, restarts=4, seed=1).grasps]
    counts = [assert_cone_facets(table[b]) for b in bases]
    assert min(counts) == 0 < max(counts)  # cones of S alone in force closure among them


@pytest.mark.parametrize("edges", [3, 5, 8])
def test_cone_facets_are_qhulls_on_random_polygons(edges):
    """Three random m-gons o + cos θ_j a + sin θ_j b in R^6, of sizes far from one."""
    rng = np.random.default_rng(edges)
    theta = 2 * np.pi * np.arange(edges) / edges
    g = np.stack([np.ones(edges), np.cos(theta), np.sin(theta)], axis=1)
    for _ in range(12):
        assert_cone_facets(g @ (rng.normal(size=(3, 3, 6)) * [[[1.0], [0.3], [0.05]]]))


def test_cone_sets_of_another_form_are_none():
    """Points that are not cone-edge polygons, and polygons within a hyperplane (a flat cone,
    which Qhull takes inside it), are None: alg1 asks Qhull."""
    rng = np.random.default_rng(0)
    theta = 2 * np.pi * np.arange(8) / 8
    g = np.stack([np.ones(8), np.cos(theta), np.sin(theta)], axis=1)
    good = g @ rng.normal(size=(3, 3, 6))
    flat = good.copy()
    flat[..., 5] = 0.0
    assert polygon_facets.three_contact_cone_facets(good) is not None
    for other in (flat, good[:, rng.permutation(8)], rng.normal(size=(3, 8, 6))):
        assert polygon_facets.three_contact_cone_facets(other) is None


def test_algorithm_1_finds_the_same_grasps_as_with_qhulls_cones(knight, monkeypatch):
    """Frictional Algorithm 1 with four fingers, cone(S) by the enumeration or by Qhull: the
    same bases, completions and iterations on every restart."""
    model = jg.ContactModel(4, mu=0.3, cone_edges=6)
    calls = []
    real = polygon_facets.three_contact_cone_facets

    def counted(wrenches):
        calls.append(1)
        return real(wrenches)

    monkeypatch.setattr(polygon_facets, "three_contact_cone_facets", counted)
    enumerated = jg.find_fc_grasps(knight, model, restarts=24, seed=5, max_iter=30)
    assert len(calls) >= 24
    monkeypatch.setattr(polygon_facets, "three_contact_cone_facets", lambda wrenches: None)
    qhull = jg.find_fc_grasps(knight, model, restarts=24, seed=5, max_iter=30)
    np.testing.assert_array_equal(enumerated.bases, qhull.bases)
    np.testing.assert_array_equal(enumerated.iterations, qhull.iterations)
    for a, b in zip(enumerated.completions, qhull.completions):
        np.testing.assert_array_equal(a, b)
    assert enumerated.found.any()
