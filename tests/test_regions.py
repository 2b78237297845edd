"""Independent contact regions (jg.contact_regions) against independent references.

The guarantee is checked by Qhull (tests/reference.py) on picks of one point per region; the
regions themselves by a point-by-point breadth-first search written without reading the kernel
(tests/reference_regions.py); the margin by moving every finger within it.
"""

import concurrent.futures
import itertools
import subprocess
import sys
import warnings

import numpy as np
import pytest
from conftest import YCB
from reference import ref_cone_edges_ok, ref_quality, ref_wrenches
from reference_regions import ref_contact_regions, ref_knn_neighbours, ref_mesh_neighbours
from scipy.spatial import ConvexHull

import jaxgrasp as jg
from jaxgrasp._src import compilation

QRTOL = 1e-9  # a pick's quality may fall short of q_min by this relative amount
PICKS = 1000  # random picks per grasp; every pick when a grasp has fewer
RATIOS = (0.25, 0.5, 0.75)
FRICTIONLESS = jg.ContactModel(7)
FRICTIONAL = [jg.ContactModel(f, mu=mu, cone_edges=8) for f in (3, 4) for mu in (0.2, 0.5)]


def load(name):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", jg.CenterWarning)
        return jg.load_object(YCB[name] if name in YCB else name)


@pytest.fixture(scope="module")
def objects():
    names = ("knight", "box", "011_banana", "025_mug", "003_cracker_box")
    return {name: load(name) for name in names}


def fc_grasps(obj, model, count, seed=0):
    """Force-closure grasps of Algorithm 1 (any FC grasp has regions)."""
    fc = jg.find_fc_grasps(obj, model, restarts=count, seed=seed)
    assert fc.found.all()
    return fc.grasps


def edges(obj, model):
    e = np.asarray(jg.force_directions(obj, model))
    assert ref_cone_edges_ok(obj.normals, e, model.mu)
    return e


def picks(regions, rng):
    """Every pick of one point per region when there are at most PICKS, else PICKS at random."""
    total = int(np.prod([len(r) for r in regions]))
    if total <= PICKS:
        return [list(p) for p in itertools.product(*regions)]
    return [[int(rng.choice(r)) for r in regions] for _ in range(PICKS)]


def worst_shortfall(obj, e, grasp_picks, q_min):
    """The largest (q_min - Q(pick)) / q_min over picks, by Qhull, on two threads."""

    def one(pick):
        w = ref_wrenches(obj.points[pick], e[pick], obj.center, obj.torque_scale)
        try:
            plain = -np.max(ConvexHull(w).equations[:, -1])
        except Exception:
            plain = 0.0
        q = plain if plain > q_min * (1 + 1e-7) else ref_quality(w)
        return (q_min - q) / q_min

    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        return max(pool.map(one, grasp_picks))


# ----------------------------------------------------------------------------------- guarantee

GUARANTEE_CASES = [
    (name, model) for name in ("knight", "box") for model in [FRICTIONLESS, *FRICTIONAL]
] + [
    ("011_banana", FRICTIONLESS),
    ("011_banana", FRICTIONAL[1]),
    ("025_mug", FRICTIONLESS),
    ("025_mug", FRICTIONAL[2]),
    ("003_cracker_box", FRICTIONLESS),
    ("003_cracker_box", FRICTIONAL[3]),
]


@pytest.mark.parametrize(
    "name, model", GUARANTEE_CASES, ids=[f"{n}-{m.fingers}:{m.mu:g}" for n, m in GUARANTEE_CASES]
)
def test_every_pick_keeps_q_min(objects, name, model):
    obj = objects[name]
    e = edges(obj, model)
    grasp = fc_grasps(obj, model, 1, seed=3)
    rng = np.random.default_rng(0)
    for ratio in RATIOS:
        reg = jg.contact_regions(obj, model, grasp, ratio=ratio)
        assert reg.status[0] == "ok"
        assert [r[0] for r in reg.regions[0]] == list(grasp[0])  # the contact first
        q_min = reg.q_min[0]
        np.testing.assert_allclose(q_min, ratio * ref_quality(ref_w(obj, e, grasp[0])), rtol=1e-9)
        assert worst_shortfall(obj, e, picks(reg.regions[0], rng), q_min) <= QRTOL


def ref_w(obj, e, grasp):
    return ref_wrenches(obj.points[grasp], e[grasp], obj.center, obj.torque_scale)


def test_regions_are_not_trivially_small(objects):
    """At ratio 0.5, most grasps have a finger whose region holds more than its contact."""
    for name in ("knight", "box", "011_banana"):
        obj = objects[name]
        for model in (FRICTIONLESS, FRICTIONAL[3]):
            reg = jg.contact_regions(obj, model, fc_grasps(obj, model, 8, seed=1), ratio=0.5)
            larger = np.mean((reg.sizes > 1).any(axis=1))
            assert larger > 0.5, (name, model, reg.sizes)


def test_regions_shrink_as_the_ratio_grows(knight):
    model = FRICTIONAL[1]
    grasps = fc_grasps(knight, model, 4)
    previous = None
    for ratio in RATIOS:
        reg = jg.contact_regions(knight, model, grasps, ratio=ratio)
        if previous is not None:
            for a, b in zip(previous.regions, reg.regions):
                for ra, rb in zip(a, b):
                    assert set(rb) <= set(ra)
        previous = reg


# ------------------------------------------------------------ the point-by-point BFS reference


def assert_same(reg, r, ref):
    assert ref["fc"]
    np.testing.assert_allclose(reg.quality[r], ref["quality"], rtol=1e-9)
    for mine, theirs in zip(reg.regions[r], ref["regions"]):
        np.testing.assert_array_equal(np.sort(mine), theirs)
    np.testing.assert_allclose(reg.margin[r], ref["margin"], rtol=1e-12)
    np.testing.assert_array_equal(reg.unconstrained[r], ref["unconstrained"])


@pytest.mark.parametrize("model", [FRICTIONLESS, jg.ContactModel(8), *FRICTIONAL[1::2]])
@pytest.mark.parametrize("connected", [True, False])
def test_same_regions_as_the_bfs_reference_on_a_mesh(knight, model, connected):
    grasps = fc_grasps(knight, model, 3, seed=5)
    neighbours = ref_mesh_neighbours(knight.mesh.faces)
    reg = jg.contact_regions(knight, model, grasps, ratio=0.4, connected=connected)
    e = edges(knight, model)
    for r, g in enumerate(grasps):
        ref = ref_contact_regions(
            *(knight.points, knight.normals, knight.center, knight.torque_scale, g, neighbours),
            mu=model.mu,
            m=model.cone_edges,
            ratio=0.4,
            connected=connected,
            edges=e,
        )
        assert_same(reg, r, ref)


def test_same_regions_as_the_bfs_reference_on_a_point_cloud(knight):
    cloud = jg.GraspObject.from_points(knight.points, knight.normals, knight.center)
    model = FRICTIONAL[2]
    grasps = fc_grasps(cloud, model, 3, seed=2)
    q_min = 0.5 * float(np.min(jg.quality(cloud, model, grasps)))
    reg = jg.contact_regions(cloud, model, grasps, q_min=q_min, graph_k=6)
    assert "6-nearest" in reg.graph
    neighbours = ref_knn_neighbours(cloud.points, 6)
    e = edges(cloud, model)
    for r, g in enumerate(grasps):
        ref = ref_contact_regions(
            *(cloud.points, cloud.normals, cloud.center, cloud.torque_scale, g, neighbours),
            mu=model.mu,
            m=model.cone_edges,
            q_min=q_min,
            edges=e,
        )
        assert_same(reg, r, ref)


def test_task_wrenches(knight):
    """Zones from task wrenches: the same regions as the reference, and every pick holds T."""
    model = FRICTIONAL[3]
    grasp = fc_grasps(knight, model, 1, seed=4)
    e = edges(knight, model)
    q = ref_quality(ref_w(knight, e, grasp[0]))
    gravity = np.zeros(6)
    gravity[2] = -0.6 * q  # a push along -z, 60% of the way to the nearest facet
    task = np.array([np.zeros(6), gravity])
    reg = jg.contact_regions(knight, model, grasp, task=task)
    assert np.isnan(reg.q_min[0]) and reg.status[0] == "ok"
    ref = ref_contact_regions(
        *(knight.points, knight.normals, knight.center, knight.torque_scale, grasp[0]),
        ref_mesh_neighbours(knight.mesh.faces),
        mu=model.mu,
        m=model.cone_edges,
        task=task,
        edges=e,
    )
    assert_same(reg, 0, ref)
    for pick in picks(reg.regions[0], np.random.default_rng(1))[:300]:
        hull = ConvexHull(ref_w(knight, e, pick))
        inside = hull.equations[:, :-1] @ task.T + hull.equations[:, -1:]
        assert np.max(inside) <= 1e-12


# ------------------------------------------------------------------------ positioning errors


def test_fingers_that_miss_by_less_than_the_margin_keep_q_min(knight):
    model = FRICTIONAL[1]
    grasps = fc_grasps(knight, model, 3, seed=6)
    reg = jg.contact_regions(knight, model, grasps, ratio=0.5)
    e = edges(knight, model)
    rng = np.random.default_rng(2)
    far = []
    for r, g in enumerate(grasps):
        distance = np.linalg.norm(knight.points[None] - knight.points[g][:, None], axis=2)
        within = [np.flatnonzero(d < m) for d, m in zip(distance, reg.margin[r])]
        moved = [[int(rng.choice(w)) for w in within] for _ in range(100)]
        assert worst_shortfall(knight, e, moved, reg.q_min[r]) <= QRTOL
        twice = [np.flatnonzero((d >= m) & (d < 2 * m)) for d, m in zip(distance, reg.margin[r])]
        moved = [[int(rng.choice(w)) for w in twice] for _ in range(100)]
        far.append(worst_shortfall(knight, e, moved, reg.q_min[r]))
    # Beyond the margin nothing is promised, and some grasp does lose q_min there.
    assert max(far) > 0


# ------------------------------------------------------------------------------- bad input


def test_a_grasp_that_is_not_fc_gets_a_status_not_an_exception(knight):
    good = fc_grasps(knight, FRICTIONLESS, 1)[0]
    bad = np.arange(7)  # seven neighbouring triangles: not force closure
    assert not jg.is_force_closure(knight, FRICTIONLESS, bad)
    reg = jg.contact_regions(knight, FRICTIONLESS, [good, bad, [-1] * 7])
    assert list(reg.status) == ["ok", "not_fc", "no_grasp"]
    assert reg.regions[1] == () and reg.sizes[1].sum() == 0 and np.isnan(reg.margin[1]).all()
    assert reg.block(1) is None and reg.block(0)["contacts"][0][0] == good[0]


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(ratio=0.0), "between 0 and 1"),
        (dict(ratio=1.0), "between 0 and 1"),
        (dict(ratio=float("nan")), "finite"),
        (dict(ratio="half"), "number"),
        (dict(ratio=0.5, q_min=0.1), "not ratio and q_min"),
        (dict(q_min=-1.0), "> 0"),
        (dict(q_min=10.0), "not below the quality"),
        (dict(task=np.ones((2, 6))), "does not hold the origin"),
        (dict(task=np.array([np.zeros(6), [5.0, 0, 0, 0, 0, 0]])), "outside the wrench hull"),
        (dict(task=np.ones(6)), "(K, 6)"),
    ],
)
def test_bad_targets_raise_one_line(knight, kwargs, message):
    grasp = fc_grasps(knight, FRICTIONLESS, 1)
    with pytest.raises(jg.InputError, match=message.replace("(", r"\(").replace(")", r"\)")) as e:
        jg.contact_regions(knight, FRICTIONLESS, grasp, **kwargs)
    assert "\n" not in str(e.value)


def test_out_of_range_contacts(knight):
    with pytest.raises(jg.InputError, match="out of range"):
        jg.contact_regions(knight, FRICTIONLESS, [0, 1, 2, 3, 4, 5, knight.n_points])


# --------------------------------------------------------------- batched and deterministic


def test_alone_or_in_a_batch_and_no_recompilation(knight):
    for model in (FRICTIONLESS, FRICTIONAL[0]):
        grasps = fc_grasps(knight, model, 20, seed=7)
        batch = jg.contact_regions(knight, model, grasps)
        compiled = len(compilation._EXECUTABLES)
        again = jg.contact_regions(knight, model, fc_grasps(knight, model, 20, seed=8))
        assert again.status.tolist() == ["ok"] * 20
        assert len(compilation._EXECUTABLES) == compiled  # same shapes: nothing new compiled
        for r in (0, 13, 19):
            alone = jg.contact_regions(knight, model, grasps[r])
            assert alone.quality[0] == batch.quality[r]
            np.testing.assert_array_equal(alone.margin[0], batch.margin[r])
            for a, b in zip(alone.regions[0], batch.regions[r]):
                np.testing.assert_array_equal(a, b)


def test_a_contact_without_a_hull_vertex_is_unconstrained(box):
    """Four frictional fingers on the box's top face and one on the bottom: a top contact inside
    the triangle of the other three has each wrench a convex combination of theirs (a wrench is
    linear in the contact's position), so it is no hull vertex and any point of the surface will
    do for it."""
    model = jg.ContactModel(5, mu=0.5)
    top = np.flatnonzero(box.normals[:, 2] < -0.99)
    bottom = np.flatnonzero(box.normals[:, 2] > 0.99)
    p = box.points
    corners = [top[np.argmin(p[top] @ d)] for d in ([1, 1, 0], [-1, 1, 0], [0, -1, 0])]
    middle = top[np.argmin(np.linalg.norm(p[top] - p[corners].mean(axis=0), axis=1))]
    under = bottom[np.argmin(np.linalg.norm(p[bottom, :2], axis=1))]
    grasp = [*corners, middle, under]
    reg = jg.contact_regions(box, model, grasp, ratio=0.5)
    assert reg.status[0] == "ok", "the hand-built grasp is not force closure"
    assert reg.unconstrained[0].tolist() == [False, False, False, True, False]
    assert reg.sizes[0, 3] == box.n_points and np.isinf(reg.margin[0, 3])
    assert "no hull vertex" in reg.summary()


# ---------------------------------------------------------------------------------- command


def test_cli_bad_ratio_is_one_line_and_status_2(tmp_path):
    out = tmp_path / "r.json"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "jaxgrasp",
            "synth",
            "knight",
            "--restarts",
            "2",
            "--regions",
            "1.5",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().count("\n") == 0 and "between 0 and 1" in done.stderr


# ---------------------------------------------------------------- result file, command, figures


def run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "jaxgrasp", *map(str, args)], capture_output=True, text=True
    )


@pytest.fixture(scope="module")
def with_regions(knight, tmp_path_factory):
    """A result file whose runs carry regions at two ratios, made by the library."""
    path = tmp_path_factory.mktemp("regions") / "knight.json"
    model = FRICTIONAL[3]
    res = jg.synthesize(knight, model, restarts=3, seed=0, strategy="first", regions=(0.25, 0.5))
    res.save(path)
    return path, res


def test_result_file_holds_the_regions(with_regions, knight):
    path, res = with_regions
    doc = jg._src.results.read_result(path)
    assert doc["settings"]["regions"] == [0.25, 0.5]
    for r, run in enumerate(doc["runs"]):
        blocks = run["regions"]
        assert [b["ratio"] for b in blocks] == [0.25, 0.5]
        for b, reg in zip(blocks, res.regions):
            assert b["grasp"] == "final" and b["contacts"][0][0] == run["final"]["contacts"][0]
            assert b["q_min"] == pytest.approx(b["ratio"] * run["final"]["quality"], rel=1e-9)
            assert [len(c) for c in b["contacts"]] == b["sizes"] == reg.sizes[r].tolist()
    rows = jg._src.results.table_rows(
        doc, cell="c", object="knight", strategy="first", seed=0, seconds=0.0
    )
    assert rows["region_ratios"][0] == [0.25, 0.5]
    assert rows["region_size_mean"][0][1] == pytest.approx(np.mean(res.regions[1].sizes[0]))
    assert "contact regions (quality >= 0.25 x Q" in res.summary()


def test_regions_command_matches_the_library(with_regions, tmp_path):
    path, res = with_regions
    out = tmp_path / "again.json"
    done = run_cli("regions", path, "--ratio", "0.5", "--out", out)
    assert done.returncode == 0, done.stderr
    assert "contact regions" in done.stdout and done.stderr == ""
    again = jg._src.results.read_result(out)
    for r, run in enumerate(again["runs"]):
        (block,) = run["regions"]
        assert block["contacts"] == [list(map(int, c)) for c in res.regions[1].regions[r]]
        assert block["graph"].startswith("mesh")


def test_regions_command_on_a_moved_mesh_falls_back_to_the_points(tmp_path, knight):
    res = jg.synthesize(knight, FRICTIONLESS, restarts=2, seed=0)
    doc = res.to_dict()
    doc["object"]["source"] = str(tmp_path / "gone.stl")
    path = tmp_path / "moved.json"
    jg._src.results.write_json(path, doc)
    done = run_cli("regions", path, "--out", tmp_path / "out.json")
    assert done.returncode == 0, done.stderr
    assert "warning" in done.stderr and "--object" in done.stderr
    block = jg._src.results.read_result(tmp_path / "out.json")["runs"][0]["regions"][0]
    assert "nearest-neighbour" in block["graph"]
    # Given the mesh again, the regions are the library's.
    done = run_cli("regions", path, "--object", "knight", "--out", tmp_path / "mesh.json")
    assert done.returncode == 0, done.stderr
    block = jg._src.results.read_result(tmp_path / "mesh.json")["runs"][0]["regions"][0]
    reg = jg.contact_regions(knight, FRICTIONLESS, res.opt.grasps)
    assert block["contacts"] == [list(map(int, c)) for c in reg.regions[0]]


@pytest.mark.parametrize(
    "case, message",
    [
        ("no_fc", "no run with an FC grasp"),
        ("not_json", "not a JSON file"),
        ("ratio", "between 0 and 1"),
        ("other_object", "is not the object of this result"),
        ("which", "invalid choice"),
    ],
)
def test_regions_command_bad_input(with_regions, tmp_path, case, message):
    path, _ = with_regions
    args = [path, "--out", tmp_path / "out.json"]
    if case == "no_fc":
        doc = jg._src.results.read_result(path)
        for run in doc["runs"]:
            run["found"] = False
        path = tmp_path / "none.json"
        jg._src.results.write_json(path, doc)
        args[0] = path
    elif case == "not_json":
        (tmp_path / "bad.json").write_text("{")
        args[0] = tmp_path / "bad.json"
    elif case == "ratio":
        args += ["--ratio", "0.5,1"]
    elif case == "other_object":
        args += ["--object", "box"]
    else:
        args += ["--which", "middle"]
    done = run_cli("regions", *args)
    assert done.returncode == 2
    assert message in done.stderr and done.stderr.strip().count("\n") == 0, done.stderr
    assert not (tmp_path / "out.json").exists()


def test_show_and_plot_draw_the_regions(with_regions, tmp_path):
    pytest.importorskip("matplotlib")
    path, _ = with_regions
    done = run_cli("show", path, "--restart", "0", "--out", tmp_path / "grasp.png")
    assert done.returncode == 0, done.stderr
    done = run_cli("show", path, "--restart", "0", "--ratio", "0.5", "--out", tmp_path / "g.png")
    assert done.returncode == 0, done.stderr
    done = run_cli("show", path, "--restart", "0", "--ratio", "0.9", "--out", tmp_path / "g.png")
    assert done.returncode == 2 and "no regions at ratio 0.9 (it has: 0.25, 0.5)" in done.stderr
    done = run_cli("plot", path, "--out", tmp_path / "figs")
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "figs" / "regions.png").stat().st_size > 10_000


def test_sweep_with_regions(tmp_path):
    pytest.importorskip("pyarrow")
    cells = jg.sweep_grid(["box"], ["7:0"], ["first"], "0:1", 3, regions=(0.5,))
    assert cells[0].name.endswith("_reg0.5")
    table = jg.sweep(cells, tmp_path / "sweep", progress=False)
    assert table.column("region_ratios").to_pylist() == [[0.5]] * 3
    assert all(m[0] > 0 for m in table.column("region_margin_min").to_pylist())
