"""`support_loops`, frictional Algorithm 2's compiled loops, against plain NumPy.

Each is a support of a few wrenches on many directions, h_c(u) = max_i w_i·u, combined with a
rest's support; NumPy's products sum in another order, so the numbers agree to rounding, and
the indices exactly (random inputs have no ties).
"""

import numpy as np
import pytest

from jaxgrasp._src import support_loops


def _unit(rng, count):
    u = rng.normal(size=(count, 6))
    return u / np.linalg.norm(u, axis=1, keepdims=True)


@pytest.mark.parametrize("count", [0, 1, 300])
def test_least_support_is_numpys_argmin(count):
    rng = np.random.default_rng(count)
    candidate, directions = rng.normal(size=(8, 6)), _unit(rng, count)
    rest = rng.normal(size=count)
    value, index = support_loops.least_support(candidate, directions, rest)
    if count == 0:
        assert (value, index) == (np.inf, -1)
        return
    trial = np.maximum(rest, np.max(candidate @ directions.T, axis=0))
    assert index == np.argmin(trial)
    np.testing.assert_allclose(value, trial.min(), rtol=1e-14)


def test_cut_bounds_are_numpys_minimum_over_the_cuts():
    """From a `start` on, per candidate's column; inf where no direction is left."""
    rng = np.random.default_rng(1)
    wrenches, directions = rng.normal(size=(50, 8, 6)), _unit(rng, 40)
    rest, cols = rng.normal(size=(4, 40)), rng.integers(0, 4, 50)
    for start in (0, 17, 40):
        got = support_loops.cut_bounds(wrenches, cols, directions, rest, start)
        support = np.max(wrenches @ directions[start:].T, axis=1)  # (B, K)
        want = np.min(np.maximum(rest[cols, start:], support), axis=1, initial=np.inf)
        np.testing.assert_allclose(got, want, rtol=1e-14)


def test_spread_starts_are_the_least_in_regions_apart():
    """The greedy choice written plainly: in ascending order of the trial's support, each
    direction more than 60 degrees from every one chosen before it; the first is
    least_support's."""
    rng = np.random.default_rng(2)
    for _ in range(20):
        candidate, directions = rng.normal(size=(8, 6)), _unit(rng, 200)
        rest = rng.normal(size=200)
        got = support_loops.spread_starts(candidate, directions, rest, 4, 0.5)
        trial = np.maximum(rest, np.max(candidate @ directions.T, axis=0))
        want = []
        for i in np.argsort(trial, kind="stable"):
            if all(directions[i] @ directions[j] < 0.5 for j in want):
                want.append(i)
            if len(want) == 4:
                break
        np.testing.assert_array_equal(got, want)
        assert got[0] == support_loops.least_support(candidate, directions, rest)[1]
    # fewer directions apart than asked for: as many as there are
    same = np.repeat(_unit(rng, 1), 5, axis=0)
    assert len(support_loops.spread_starts(candidate, same, np.zeros(5), 4, 0.5)) == 1
