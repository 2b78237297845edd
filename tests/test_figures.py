"""Figures: plot_results on a result file and on a sweep, show_grasp, and their bad input."""

import json
import pathlib
import shutil
import sys

import numpy as np
import pytest

import jaxgrasp as jg
from jaxgrasp._src import plots, render  # import matplotlib only when a figure is drawn

pytest.importorskip("matplotlib")

FIGURES = ("initial_vs_final", "quality_vs_iteration", "improvement_factor")


@pytest.fixture(scope="module")
def results(knight, tmp_path_factory):
    """Two result files: 7 frictionless fingers, and 4 frictional ones (cone edges in the file)."""
    folder = tmp_path_factory.mktemp("results")
    plain = jg.synthesize(knight, jg.ContactModel(7), restarts=4, seed=0)
    friction = jg.synthesize(
        knight, jg.ContactModel(4, mu=0.2, cone_edges=8), restarts=2, seed=0, max_iter_opt=3
    )
    plain.save(folder / "plain.json")
    friction.save(folder / "friction.json")
    return folder / "plain.json", folder / "friction.json"


def _rows(path, cell, strategy):
    """The sweep table's rows for a result file, as a sweep writes them."""
    doc = json.loads(path.read_text())
    model, rows = doc["model"], []
    for run in doc["runs"]:
        found = run["found"]
        rows.append(
            {
                "cell": cell,
                "object": doc["object"]["source"],
                "fingers": model["fingers"],
                "mu": float(model["mu"]),
                "cone_edges": model["cone_edges"],
                "strategy": strategy,
                "seed": 0,
                "restart": run["restart"],
                "found": found,
                "status": run["status"],
                "q_initial": run["initial"]["quality"] if found else float("nan"),
                "q_final": run["final"]["quality"] if found else float("nan"),
                "alg1_iterations": run["alg1"]["iterations"],
                "alg2_iterations": run["alg2"]["iterations"] if found else 0,
                "alg1_completions": run["alg1"]["fc_grasps"],
                "seconds": 0.01,
                "contacts_initial": run["initial"]["contacts"] if found else [],
                "contacts_final": run["final"]["contacts"] if found else [],
            }
        )
    return rows


@pytest.fixture(scope="module")
def sweep_dir(results, tmp_path_factory):
    """restarts.parquet and cells/*.json from the two result files: two groups."""
    pa = pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    folder = tmp_path_factory.mktemp("sweep")
    (folder / "cells").mkdir()
    rows = []
    for path, cell in zip(results, ("knight_f7_mu0_best_s0", "knight_f4_mu0.2_best_s0")):
        shutil.copy(path, folder / "cells" / f"{cell}.json")
        rows += _rows(path, cell, "best")
    pq.write_table(pa.Table.from_pylist(rows), folder / "restarts.parquet")
    return folder


def _check_png(path, min_kb=10):
    from matplotlib.image import imread

    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data) > min_kb * 1024
    pixels = imread(path)[..., :3]
    assert pixels.var() > 1e-3  # not one flat colour
    assert (pixels.mean(-1) < 0.9).mean() > 0.01  # something drawn on the white


def _check_svg(path):
    text = path.read_text()
    assert text.lstrip().startswith("<?xml") and "<svg" in text and text.rstrip().endswith("</svg>")
    assert len(text) > 10 * 1024


def _check_figures(paths, out):
    assert sorted(paths) == sorted(str(out / f"{n}.{e}") for n in FIGURES for e in ("png", "svg"))
    for name in FIGURES:
        _check_png(out / f"{name}.png")
        _check_svg(out / f"{name}.svg")


def test_plot_results_of_a_result_file(results, tmp_path):
    out = tmp_path / "figs"
    _check_figures(jg.plot_results(results[0], out), out)


def test_plot_results_of_a_sweep(sweep_dir, tmp_path):
    out = tmp_path / "figs"
    _check_figures(jg.plot_results(sweep_dir, out), out)


def test_sweep_groups_and_histories(sweep_dir, results):
    table, histories = plots._load_source(str(sweep_dir))
    assert len(table["cell"]) == 6
    assert {k[1:4] for k in histories} == {(7, 0.0, 8), (4, 0.2, 8)}  # fingers, mu, cone edges
    doc = json.loads(results[0].read_text())
    assert histories[("knight", 7, 0.0, 8, "best")] == [
        r["alg2"]["history"] for r in doc["runs"] if r["found"]
    ]
    labels = {plots._label(k, ["fingers", "mu", "cone_edges"]) for k in histories}
    assert labels == {"7 fingers, frictionless", "4 fingers, μ = 0.2, m = 8"}


def test_result_file_as_one_cell_table(results):
    table, histories = plots._load_source(str(results[1]))
    doc = json.loads(results[1].read_text())
    assert set(table["strategy"]) == {"-"} and set(table["object"]) == {"knight"}
    assert table["q_final"] == [r["final"]["quality"] for r in doc["runs"]]
    assert len(next(iter(histories.values()))) == sum(r["found"] for r in doc["runs"])


@pytest.mark.parametrize("kind", ["plain", "friction", "mesh"])
def test_show_grasp(results, knight, tmp_path, kind):
    path = results[1] if kind == "friction" else results[0]
    mesh = knight.mesh if kind == "mesh" else None
    restart = json.loads(path.read_text())["runs"][-1]["restart"]
    out = tmp_path / f"{kind}.png"
    assert jg.show_grasp(path, restart, out, object_mesh=mesh) == str(out)
    _check_png(out, min_kb=30)


def test_show_grasp_svg_and_mesh_path(results, tmp_path):
    out = tmp_path / "grasp.svg"
    jg.show_grasp(
        results[1],
        0,
        out,
        object_mesh=pathlib.Path(jg.__file__).parent / "data" / "knight_4750.stl",
    )
    _check_svg(out)


def test_view_faces_the_contacts():
    outward = np.array([[0.0, 1.0, 0.0], [0.2, 0.9, 0.1], [-0.1, 0.8, 0.3]])
    elev, azim = render._best_view(outward, np.random.default_rng(0).normal(size=(50, 3)))
    assert np.all(outward @ render._camera(elev, azim)[0] > 0)


def test_object_names():
    assert plots.object_name("knight") == "knight"
    assert plots.object_name("/m/knight_4750.stl") == "knight_4750"
    assert plots.object_name("/m/ycb/011_banana/textured.obj") == "011_banana"


def _broken(tmp_path, results, edit):
    doc = json.loads(results[0].read_text())
    edit(doc)
    path = tmp_path / "broken.json"
    path.write_text(json.dumps(doc))
    return path


def _not_found(doc):
    run = doc["runs"][1]
    for key in ("initial", "final", "alg2"):
        run.pop(key)
    run.update(found=False, status="exhausted")


@pytest.mark.parametrize(
    "case, message",
    [
        ("missing", "cannot read"),
        ("not json", "not a JSON"),
        ("schema", "not a jaxgrasp.result/1"),
        ("restart absent", "restart 99 is not in"),
        ("not found", "found no FC grasp"),
        ("extension", "must end in .png or .svg"),
        ("no runs", "has no runs"),
    ],
)
def test_show_grasp_bad_input(results, tmp_path, case, message):
    path, restart, out = results[0], 0, tmp_path / "g.png"
    if case == "missing":
        path = tmp_path / "nothing.json"
    elif case == "not json":
        path = tmp_path / "text.json"
        path.write_text("not json {")
    elif case == "schema":
        path = _broken(tmp_path, results, lambda d: d.update(schema="other/2"))
    elif case == "restart absent":
        restart = 99
    elif case == "not found":
        path, restart = _broken(tmp_path, results, _not_found), 1
    elif case == "extension":
        out = tmp_path / "g.jpg"
    elif case == "no runs":
        path = _broken(tmp_path, results, lambda d: d.update(runs=[]))
    with pytest.raises(jg.InputError, match=message) as err:
        jg.show_grasp(path, restart, out)
    assert "\n" not in str(err.value)
    assert not out.exists()


def test_plot_results_bad_input(results, tmp_path):
    with pytest.raises(jg.InputError, match="cannot read"):
        jg.plot_results(tmp_path / "nothing.json", tmp_path / "out")
    (tmp_path / "empty_sweep").mkdir()
    with pytest.raises(jg.InputError, match="restarts.parquet"):
        jg.plot_results(tmp_path / "empty_sweep", tmp_path / "out")
    with pytest.raises(jg.InputError, match="not a jaxgrasp.result/1"):
        jg.plot_results(_broken(tmp_path, results, lambda d: d.pop("schema")), tmp_path / "o")


def test_without_matplotlib(results, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib.backends.backend_agg", None)
    with pytest.raises(jg.InputError, match=r"pip install 'jaxgrasp\[plot\]'"):
        jg.plot_results(results[0], tmp_path / "figs")
    with pytest.raises(jg.InputError, match="matplotlib"):
        jg.show_grasp(results[0], 0, tmp_path / "g.png")
