"""The batched driver: restart independence, no recompilation, fingers, the result file."""

import json
import logging
import os

import numpy as np
import pytest
from reference import ref_quality

import jaxgrasp as jg
from jaxgrasp._src.results import completion_grasps


def _same_fc(a, i, b, j):
    assert a.status[i] == b.status[j]
    assert a.iterations[i] == b.iterations[j]
    assert np.array_equal(a.bases[i], b.bases[j])
    assert np.array_equal(a.grasps[i], b.grasps[j])
    assert np.array_equal(a.completions[i], b.completions[j])


def test_restart_same_alone_in_batch_and_in_chunks(knight):
    model = jg.ContactModel(7)
    batch = jg.synthesize(knight, model, restarts=64, seed=5)
    chunks = [
        jg.synthesize(knight, model, restarts=16, seed=5, first_restart=s) for s in (0, 16, 32, 48)
    ]
    for i in (0, 17, 40, 63):
        alone = jg.synthesize(knight, model, restarts=1, seed=5, first_restart=i)
        chunk = chunks[i // 16]
        _same_fc(batch.fc, i, alone.fc, 0)
        _same_fc(batch.fc, i, chunk.fc, i % 16)
        for other, k in ((alone, 0), (chunk, i % 16)):
            assert np.array_equal(batch.opt.grasps[i], other.opt.grasps[k])
            assert batch.opt.quality[i] == other.opt.quality[k]


def test_frictional_restart_same_alone_and_in_batch(knight):
    model = jg.ContactModel(4, mu=0.2, cone_edges=8)
    batch = jg.find_fc_grasps(knight, model, restarts=3, seed=2)
    alone = jg.find_fc_grasps(knight, model, restarts=1, seed=2, first_restart=2)
    _same_fc(batch, 2, alone, 0)


def test_seeds_differ(knight):
    a = jg.find_fc_grasps(knight, jg.ContactModel(7), restarts=4, seed=0)
    b = jg.find_fc_grasps(knight, jg.ContactModel(7), restarts=4, seed=1)
    assert not np.array_equal(a.bases, b.bases)


def test_new_seed_does_not_recompile(knight, caplog):
    model = jg.ContactModel(7)
    jg.synthesize(knight, model, restarts=8, seed=0)
    import jax

    jax.config.update("jax_log_compiles", True)
    try:
        with caplog.at_level(logging.DEBUG):
            again = jg.synthesize(knight, model, restarts=8, seed=123)
    finally:
        jax.config.update("jax_log_compiles", False)
    compiles = [r for r in caplog.records if "Compiling" in r.getMessage()]
    assert compiles == []
    assert again.timing["compile_s"] == 0.0


@pytest.mark.parametrize(
    "fingers,mu", [(7, 0.0), (8, 0.0), (10, 0.0), (3, 0.5), (4, 0.2), (5, 0.2)]
)
def test_any_number_of_fingers_finds_and_improves(knight, fingers, mu):
    model = jg.ContactModel(fingers, mu=mu, cone_edges=8)
    res = jg.synthesize(knight, model, restarts=2, seed=0, max_iter_opt=4 if mu else 200)
    assert res.fc.found.all()
    assert np.all(res.opt.initial_quality > 0)
    assert np.all(res.opt.quality > res.opt.initial_quality)
    assert np.all(jg.is_force_closure(knight, model, res.opt.grasps))


@pytest.mark.parametrize("fingers,mu", [(7, 0.0), (4, 0.2)])
def test_initial_best_starts_from_the_best_completion(knight, fingers, mu):
    """Algorithm 2 starts from each restart's best completion of S: its quality is the largest
    of Qhull's over every completion (all restarts' completions go to one quality call)."""
    model = jg.ContactModel(fingers, mu=mu, cone_edges=8)
    res = jg.synthesize(knight, model, restarts=3, seed=3, initial="best", max_iter_opt=1)
    assert res.fc.found.all()
    for r in range(3):
        options = completion_grasps(res.fc.bases[r], res.fc.completions[r])
        best = max(ref_quality(jg.grasp_wrenches(knight, model, g)) for g in options)
        assert res.opt.initial_quality[r] == pytest.approx(best, rel=1e-9)


def test_result_file(tmp_path, knight):
    model = jg.ContactModel(4, mu=0.2, cone_edges=8)
    res = jg.synthesize(knight, model, restarts=2, seed=0, max_iter_opt=2)
    path = tmp_path / "out" / "result.json"
    res.save(path)
    doc = json.loads(path.read_text())
    assert doc["schema"] == "jaxgrasp.result/1"
    assert (
        doc["object"]["n_points"]
        == 4750
        == len(doc["object"]["points"])
        == len(doc["object"]["normals"])
    )
    assert doc["model"] == {"fingers": 4, "mu": 0.2, "cone_edges": 8}
    assert set(doc["timing"]) >= {"compile_s", "alg1_s", "alg2_s", "total_s"}
    assert [run["restart"] for run in doc["runs"]] == [0, 1]
    for run, r in zip(doc["runs"], range(2)):
        assert run["found"] and run["status"] == "found"
        assert run["alg1"]["fc_grasps"] == len(res.fc.completions[r])
        for key in ("initial", "final"):
            g = run[key]
            assert len(g["contacts"]) == 4 and np.array(g["edges"]).shape == (4, 8, 3)
            assert np.allclose(g["points"], np.array(doc["object"]["points"])[g["contacts"]])
        h = run["alg2"]["history"]
        assert h[0] == run["initial"]["quality"] and h[-1] == run["final"]["quality"]
        assert len(h) == run["alg2"]["iterations"] + 1
    assert not list(path.parent.glob(".tmp-*"))
    umask = os.umask(0o022)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask  # as any file the user writes


def test_result_file_without_grasps(tmp_path):
    obj = jg.GraspObject.from_points(np.eye(3).repeat(3, 0), -np.eye(3).repeat(3, 0), np.zeros(3))
    res = jg.synthesize(obj, jg.ContactModel(7), restarts=2)
    res.save(tmp_path / "r.json")
    runs = json.loads((tmp_path / "r.json").read_text())["runs"]
    assert [r["found"] for r in runs] == [False, False]
    assert all("initial" not in r and r["status"] == "no_fc_possible" for r in runs)
    assert "no FC grasp" in res.summary()


def test_optimize_no_grasps(knight):
    opt = jg.optimize(knight, jg.ContactModel(4, mu=0.2), np.zeros((0, 4), int))
    assert opt.grasps.shape == (0, 4) and opt.quality.shape == (0,) and opt.history.shape[0] == 0


def test_optimize_passes_missing_rows_through(knight):
    model = jg.ContactModel(7)
    fc = jg.find_fc_grasps(knight, model, restarts=2, seed=0)
    grasps = np.vstack([fc.grasps[:1], np.full((1, 7), -1)])
    opt = jg.optimize(knight, model, grasps)
    assert np.all(opt.grasps[1] == -1) and opt.quality[1] == 0 and opt.iterations[1] == 0
    assert opt.quality[0] > opt.initial_quality[0] > 0


@pytest.mark.parametrize(
    "name,fingers,mu,strategy",
    [("knight", 4, 0.2, "best"), ("knight", 4, 0.2, "first"), ("knight", 3, 0.5, "first")]
    + [("box", 4, 0.5, "best")],
)
def test_frictional_pruning_changes_no_path(request, name, fingers, mu, monkeypatch, strategy):
    """The cutting planes from losing candidates, the bounds over subsets of the directions
    (the three-finger NumPy prefilter, the kernel's first pass), computing full bounds only as
    the search reaches them and proving candidates lose by the polar ascent only save time:
    without them (every candidate's bound over every direction, all of them sorted up front,
    and an exact hull for every candidate within it) the optimiser takes the same swaps to the
    same qualities. The box's mirror-image
    candidates tie exactly, and the pruning changes which of them is tried first: "best" still
    takes the same one (the lowest point index within TIE_RTOL); "first" orders by bound, which
    the pruning leaves exact."""
    from jaxgrasp._src import alg2_hull, sizes

    def sorted_up_front(rows, ceilings, exact, n_cols, floor, tighter=None):
        bounds = exact(rows).ravel()
        flat = (rows[:, None] * n_cols + np.arange(n_cols)).ravel()
        by = np.lexsort((flat, -bounds))
        by = by[bounds[by] > floor]
        given = [0]

        def take(size):  # in_bound_order's batches, from the pairs sorted up front
            part = by[given[0] : given[0] + size]
            given[0] += len(part)
            return flat[part], bounds[part]

        return take

    proofs = []

    def counted(*args):
        proofs.append(short_direction(*args))
        return proofs[-1]

    short_direction = alg2_hull.short_direction
    obj = request.getfixturevalue(name)
    model = jg.ContactModel(fingers, mu=mu, cone_edges=8)
    start = jg.find_fc_grasps(obj, model, restarts=3, seed=4).grasps
    monkeypatch.setattr(alg2_hull, "short_direction", counted)
    pruned = jg.optimize(obj, model, start, strategy=strategy, max_iter=3)
    assert any(u is not None for u in proofs)  # some candidates were proved to lose without a hull
    monkeypatch.setattr(alg2_hull, "short_direction", lambda *args: None)
    monkeypatch.setattr(alg2_hull._Cuts, "add", lambda self, equations, best_q: None)
    monkeypatch.setattr(alg2_hull, "PREFILTER_DIRECTIONS", 1 << 20)
    monkeypatch.setattr(alg2_hull, "BOUND_FIRST_PASS", 1 << 20)
    monkeypatch.setattr(alg2_hull, "in_bound_order", sorted_up_front)
    plain = jg.optimize(obj, model, start, strategy=strategy, max_iter=3)
    assert sizes.PREFILTER_DIRECTIONS > 0
    assert np.array_equal(pruned.grasps, plain.grasps)
    np.testing.assert_array_equal(pruned.history, plain.history)
    assert np.all(pruned.iterations > 0)


@pytest.mark.parametrize("strategy", ["best", "first"])
def test_point_padding_changes_nothing(knight, monkeypatch, strategy):
    """The points are padded with zero wrenches to a multiple of 128 (XLA's loops are faster);
    without the padding Algorithm 1 finds the same grasps and Algorithm 2 takes the same swaps."""
    model = jg.ContactModel(7)
    fc_padded = jg.find_fc_grasps(knight, model, restarts=8, seed=1)
    padded = jg.optimize(knight, model, fc_padded.grasps, strategy=strategy)
    from jaxgrasp._src import sizes

    monkeypatch.setattr(sizes, "POINT_ALIGN", 1)  # 4750 points as they are
    fc_plain = jg.find_fc_grasps(knight, model, restarts=8, seed=1)
    plain = jg.optimize(knight, model, fc_padded.grasps, strategy=strategy)
    assert knight.n_points % 128 != 0
    for i in range(8):
        _same_fc(fc_padded, i, fc_plain, i)
    assert np.array_equal(padded.grasps, plain.grasps)
    np.testing.assert_array_equal(padded.history, plain.history)
    assert np.all(padded.iterations > 0)
