"""Sweeps: the table, resuming after SIGKILL, the Dask executor, the TOML file, bad input."""

import signal
import subprocess
import sys
import time

import pytest

pq = pytest.importorskip("pyarrow.parquet")

import jaxgrasp as jg  # noqa: E402
from jaxgrasp._src.results import COLUMNS  # noqa: E402


def _rows(table):
    """The table without the wall-clock column, as a list of row dicts."""
    return table.drop(["seconds"]).to_pylist()


def _cli(*args, **kw):
    return subprocess.run(
        [sys.executable, "-m", "jaxgrasp", *args], capture_output=True, text=True, **kw
    )


@pytest.fixture(scope="module")
def local_table(tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    cells = jg.sweep_grid(["box", "knight"], ["7:0"], ["best", "first"], "0:2", 3)
    return cells, jg.sweep(cells, str(out), progress=False), out


def test_table_matches_synthesize(local_table):
    cells, table, out = local_table
    assert table.num_rows == len(cells) * 3 == 24
    assert table.column_names == list(COLUMNS)
    rows = table.to_pylist()
    assert [(r["object"], r["strategy"], r["seed"], r["restart"]) for r in rows[:6]] == [
        ("box", "best", 0, 0),
        ("box", "best", 0, 1),
        ("box", "best", 0, 2),
        ("box", "best", 1, 0),
        ("box", "best", 1, 1),
        ("box", "best", 1, 2),
    ]
    res = jg.synthesize(
        jg.load_object("knight"), jg.ContactModel(7), restarts=3, seed=1, strategy="first"
    )
    mine = [
        r for r in rows if r["object"] == "knight" and r["strategy"] == "first" and r["seed"] == 1
    ]
    assert [r["q_final"] for r in mine] == res.opt.quality.tolist()
    assert [r["contacts_final"] for r in mine] == res.opt.grasps.tolist()
    assert [r["alg1_completions"] for r in mine] == [len(c) for c in res.fc.completions]
    for cell in cells:
        assert (out / "cells" / f"{cell.name}.json").exists()


def test_toml_gives_the_same_cells(tmp_path):
    conf = tmp_path / "sweep.toml"
    conf.write_text(
        'objects = ["box", "knight"]\nmodel = ["7:0"]\nstrategy = ["best", "first"]\n'
        'seeds = "0:2"\nrestarts = 3\n'
    )
    assert jg.read_sweep_config(str(conf)) == jg.sweep_grid(
        ["box", "knight"], ["7:0"], ["best", "first"], "0:2", 3
    )


def test_resume_after_sigkill(tmp_path, local_table):
    _, reference, _ = local_table
    out = tmp_path / "killed"
    args = [
        "sweep",
        "--objects",
        "box,knight",
        "--model",
        "7:0",
        "--strategy",
        "best,first",
        "--seeds",
        "0:2",
        "--restarts",
        "3",
        "--out",
        str(out),
        "--no-progress",
    ]
    proc = subprocess.Popen(
        [sys.executable, "-m", "jaxgrasp", *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    cells = out / "cells"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        if cells.exists() and len(list(cells.glob("*.parquet"))) >= 2:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = {p.name: p.stat().st_mtime_ns for p in cells.glob("*.parquet")}
    assert 2 <= len(done) < 8, "the kill should land mid-sweep"
    run = _cli(*args)
    assert run.returncode == 0, run.stderr
    for name, mtime in done.items():
        assert (cells / name).stat().st_mtime_ns == mtime, f"{name} was recomputed"
    table = pq.read_table(out / "restarts.parquet")
    assert _rows(table) == _rows(reference)
    assert not list(cells.glob(".tmp-*"))


def test_dask_local_cluster_gives_the_same_table(tmp_path, local_table):
    pytest.importorskip("dask.distributed")
    cells, reference, _ = local_table
    table = jg.sweep(cells, str(tmp_path), executor="dask", workers=2, progress=False)
    assert _rows(table) == _rows(reference)


@pytest.mark.parametrize(
    "args",
    [
        ["sweep", "--objects", "knight", "--model", "7", "--out", "X"],
        ["sweep", "--objects", "knight", "--model", "5:0", "--out", "X"],
        ["sweep", "--objects", "knight", "--seeds", "a:b", "--out", "X"],
        ["sweep", "--objects", "knight", "--strategy", "worst", "--out", "X"],
        ["sweep", "no-such.toml", "--out", "X"],
        ["sweep", "--out", "X"],
        [
            "sweep",
            "--objects",
            "knight",
            "--executor",
            "dask",
            "--scheduler",
            "tcp://127.0.0.1:1",
            "--out",
            "X",
        ],
    ],
)
def test_bad_sweeps(tmp_path, args):
    args = [str(tmp_path / a) if a == "X" else a for a in args]
    run = _cli(*args, timeout=120)
    assert run.returncode == 2, run.stderr
    assert run.stderr.strip().splitlines()[-1].startswith("jaxgrasp: error:"), run.stderr
    assert "Traceback" not in run.stderr


def test_unknown_toml_key(tmp_path):
    conf = tmp_path / "s.toml"
    conf.write_text('objects = ["knight"]\nfingers = 7\n')
    with pytest.raises(jg.InputError, match="unknown keys"):
        jg.read_sweep_config(str(conf))
