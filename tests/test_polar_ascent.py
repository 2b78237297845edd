"""`polar_ascent.short_direction` against Qhull (tests/reference.py's ref_quality).

The ascent proves that a wrench set's largest ball is at most a target: whatever it returns
must be a unit direction whose support is at most the target (so that Qhull's quality is too),
on real frictional grasps of the knight and on sets that do not contain the origin. On a
6-simplex every two vertices of the polar are adjacent, so its only local maximum is the
global one, and the ascent must find the nearest facet from any start.
"""

import numpy as np
import pytest
from reference import contact_wrenches, ref_quality

import jaxgrasp as jg
from jaxgrasp._src.contact import object_wrenches
from jaxgrasp._src.polar_ascent import short_direction


def _unit(rng, count):
    u = rng.normal(size=(count, 6))
    return u / np.linalg.norm(u, axis=1, keepdims=True)


def _least(w, directions):
    """The direction of least support, where Algorithm 2 starts a walk."""
    return directions[np.argmin(np.max(w @ directions.T, axis=0))]


@pytest.mark.parametrize("fingers,mu", [(3, 0.5), (4, 0.2), (4, 0.5)])
def test_every_direction_found_is_a_proof(knight, fingers, mu):
    """Force-closure grasps of the knight (Algorithm 1's) and random ones (mostly not): each
    direction returned has support <= target and Qhull's quality is <= target; a target below
    the quality is never proved; targets 5 % and 50 % above it, and 1e-9 for grasps that are
    not force closure, are proved for most (the walk is a local search, so not for all)."""
    rng = np.random.default_rng(7)
    model = jg.ContactModel(fingers, mu=mu, cone_edges=8)
    wrenches = contact_wrenches(
        knight.points, knight.normals, knight.center, knight.torque_scale, mu=mu, m=8
    )  # (N, 8, 6), the reference's
    fc = jg.find_fc_grasps(knight, model, restarts=20, seed=2).grasps
    random = [rng.choice(len(wrenches), fingers, replace=False) for _ in range(20)]
    proved = tried = 0
    for grasp in list(fc) + random:
        w = wrenches[grasp].reshape(-1, 6)
        q = ref_quality(w)
        starts = _unit(rng, 200)
        for target in [0.99 * q, 1.05 * q, 1.5 * q] if q > 0 else [1e-9]:
            u = short_direction(w, _least(w, starts), target)
            if u is not None:
                assert np.isclose(np.linalg.norm(u), 1.0)
                assert np.max(w @ u) <= target
                assert q <= target + 1e-12
            if target < q:
                assert u is None  # no direction has support below the largest ball
            else:
                tried += 1
                proved += u is not None
    assert tried >= 40 and proved >= 0.7 * tried


def test_simplex_nearest_facet_from_any_start():
    """7 random points around the origin in R^6: from any start the walk reaches the facet
    nearest the origin (Qhull's quality), the polar being a simplex."""
    rng = np.random.default_rng(3)
    done = 0
    while done < 40:
        w = rng.normal(size=(7, 6))
        q = ref_quality(w)
        if q <= 1e-3:
            continue  # origin outside or nearly on the boundary
        for start in _unit(rng, 5):
            u = short_direction(w, start, q * (1 + 1e-9))
            assert u is not None
            np.testing.assert_allclose(np.max(w @ u), q, rtol=1e-9)
        done += 1


def test_start_normal_to_its_face():
    """A start along the wrench of largest norm puts x on that one row's face and normal to it,
    so x's projection onto the face is zero: the walk leaves both ways along a direction inside
    the face, and on a 6-simplex still reaches the nearest facet."""
    rng = np.random.default_rng(3)
    done = 0
    while done < 20:
        w = rng.normal(size=(7, 6))
        q = ref_quality(w)
        top = np.argmax(np.linalg.norm(w, axis=1))
        start = w[top] / np.linalg.norm(w[top])
        if q <= 1e-3 or np.argmax(w @ start) != top:
            continue
        trace = np.zeros(2, np.int64)
        u = short_direction(w, start, q * (1 + 1e-9), trace=trace)
        assert trace[1] == 1  # the first step went both ways inside the face
        assert u is not None
        np.testing.assert_allclose(np.max(w @ u), q, rtol=1e-9)
        done += 1


def test_origin_outside_gives_a_separating_direction():
    """Points far from the origin: the polar is unbounded, and the walk returns a direction
    whose support is <= 0 (the quality is 0) from any start."""
    rng = np.random.default_rng(5)
    for _ in range(20):
        w = rng.normal(size=(24, 6)) * 0.3 + 3 * _unit(rng, 1)
        assert ref_quality(w) == 0.0
        for start in _unit(rng, 3):
            u = short_direction(w, start, 1e-9)
            assert u is not None and np.max(w @ u) <= 1e-9


def test_degenerate_vertices_are_walked(knight):
    """One contact's eight wrenches are coplanar (a 2-flat), so facets through them make
    degenerate vertices of the polar (more than six active rows): on optimised grasps, where
    such facets are near the origin, the walk meets them and still proves a target 5 % above
    the quality for most grasps from random starts."""
    model = jg.ContactModel(4, mu=0.5, cone_edges=8)
    grasps = jg.find_fc_grasps(knight, model, restarts=6, seed=1).grasps
    opt = jg.optimize(knight, model, grasps, strategy="first", max_iter=4)
    wrenches = object_wrenches(knight, model)  # the optimiser's own, so that q is theirs
    rng = np.random.default_rng(0)
    trace = np.zeros(2, np.int64)  # [0]: the most rows active at a vertex stepped from
    proved = 0
    for grasp, q in zip(opt.grasps, opt.quality):
        w = wrenches[grasp].reshape(-1, 6)
        assert np.isclose(ref_quality(w), q, rtol=1e-9)
        u = short_direction(w, _least(w, _unit(rng, 500)), q * 1.05, trace=trace)
        if u is not None:
            assert np.max(w @ u) <= q * 1.05
            proved += 1
    assert trace[0] > 6
    assert proved >= 4
