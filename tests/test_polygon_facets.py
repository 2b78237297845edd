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
