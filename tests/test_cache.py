"""What the persistent cache keeps besides kernels: a mesh file's object, and whether an object
admits force closure. Each kept answer must equal the one computed without the cache."""

import json
import os
import pickle
import shutil
import subprocess
import sys
import warnings

import numpy as np
import pytest
from conftest import ORIGINAL_KNIGHT

import jaxgrasp as jg
from jaxgrasp._src import alg1, compilation, object_cache, objects


@pytest.fixture
def cache_on(tmp_path, monkeypatch):
    """The persistent cache in tmp_path, for this test only (what persistent_folder reads)."""
    monkeypatch.setattr(compilation, "_TRACED_FOLDER", [str(tmp_path / "traced")])
    return tmp_path


def fresh(path, **options):
    """load_object without the cache, and the warnings it gives."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        obj = objects.load_object(path, **options)
    return obj, caught


def loaded(path, **options):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        obj = jg.load_object(path, **options)  # the line the warnings must point at
    return obj, caught


def same_object(a, b):
    return (
        np.array_equal(a.points, b.points)
        and np.array_equal(a.normals, b.normals)
        and np.array_equal(a.center, b.center)
        and a.torque_scale == b.torque_scale
        and (a.source, a.center_kind, a.normals_kind) == (b.source, b.center_kind, b.normals_kind)
    )


def test_importing_jaxgrasp_imports_neither_scipy_nor_trimesh():
    """Each command pays its imports: SciPy and trimesh took 0.5 s of `jaxgrasp synth`'s start,
    and are imported where they are used."""
    code = "import sys, jaxgrasp; print(sorted({m.split('.')[0] for m in sys.modules}))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    modules = eval(out.stdout)
    assert "jaxgrasp" in modules and "scipy" not in modules and "trimesh" not in modules


@pytest.mark.parametrize(
    "path, options",
    [
        (ORIGINAL_KNIGHT, {}),  # not watertight: a CenterWarning
        ("knight", {}),
        ("box", {"center": [1.0, 2.0, 3.0], "torque_scale": 50.0}),
    ],
)
def test_a_kept_object_is_the_object_loaded(cache_on, path, options):
    """The second load comes from the cache: the same arrays, kinds and warnings (at the
    caller's line), and the same mesh when it is asked for."""
    reference, reference_warnings = fresh(path, **options)
    first, first_warnings = loaded(path, **options)
    assert len(list((cache_on / "objects").iterdir())) == 1
    second, second_warnings = loaded(path, **options)
    assert type(second) is not type(reference)  # it did come from the cache
    for obj, caught in ((first, first_warnings), (second, second_warnings)):
        assert same_object(obj, reference)
        assert [(w.category, str(w.message)) for w in caught] == [
            (w.category, str(w.message)) for w in reference_warnings
        ]
        assert all(w.filename == __file__ for w in caught)
    assert np.array_equal(second.mesh.faces, reference.mesh.faces)
    assert np.array_equal(second.mesh.vertices, reference.mesh.vertices)
    again = pickle.loads(pickle.dumps(second))
    assert same_object(again, reference) and len(again.mesh.faces) == len(reference.mesh.faces)


def test_an_object_is_kept_per_file_content_centre_and_torque_scale(cache_on, tmp_path):
    path = tmp_path / "knight.stl"
    shutil.copy(ORIGINAL_KNIGHT, path)
    first, _ = loaded(str(path))
    centred, _ = loaded(str(path), center=[15.0, 22.0, 16.0])
    assert not np.array_equal(first.center, centred.center)
    cached, _ = loaded(str(path))
    assert same_object(cached, first)
    # a changed file is a new object: loaded again, not the kept one
    shutil.copy(objects.knight_file(), path)
    changed, _ = loaded(str(path))
    reference, _ = fresh(str(path))
    assert same_object(changed, reference) and changed.n_points != first.n_points
    assert len(list((cache_on / "objects").iterdir())) == 3
    # the kept object's mesh is read from its file when asked for: not a different one
    with pytest.raises(jg.InputError, match="has changed since it was loaded"):
        cached.mesh  # noqa: B018


def test_a_damaged_kept_object_is_loaded_again(cache_on):
    loaded("knight")
    (path,) = (cache_on / "objects").iterdir()
    path.write_bytes(path.read_bytes()[:100])  # cut short
    obj, _ = loaded("knight")
    assert same_object(obj, fresh("knight")[0]) and path.stat().st_size > 1000


def test_bad_input_still_fails_with_the_cache_on(cache_on, tmp_path):
    with pytest.raises(jg.InputError, match="center must be three finite numbers"):
        jg.load_object("knight", center=[1.0, 2.0])
    with pytest.raises(jg.InputError, match="torque_scale must be a positive number"):
        jg.load_object("knight", torque_scale=-1.0)
    empty = tmp_path / "empty.stl"
    empty.write_bytes(b"")
    with pytest.raises(jg.InputError, match="is empty"):
        jg.load_object(str(empty))
    assert not (cache_on / "objects").exists() or not any((cache_on / "objects").iterdir())


def test_a_file_the_cache_cannot_read_is_loaded_as_without_it(cache_on, monkeypatch):
    """No key without the file's bytes: the load goes on (and says what is wrong, if the
    file cannot be read at all) instead of failing in the cache."""

    def unreadable(path):
        raise PermissionError(13, "Permission denied", path)

    monkeypatch.setattr(object_cache, "_file_bytes", unreadable)
    obj, _ = loaded("knight")
    assert type(obj) is jg.GraspObject and same_object(obj, fresh("knight")[0])
    assert not (cache_on / "objects").exists()


def half_ellipsoid(n=400, seed=0):
    """The upper half of an ellipsoid with semi-axes 1, 2, 3: its wrenches span R^6 (its normals
    meet in no point), but every inward normal points down, so no positive combination of
    forces is zero: force closure is impossible without friction, and the LP must say so."""
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n, 3))
    u[:, 2] = np.abs(u[:, 2]) + 0.1
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    axes = np.array([1.0, 2.0, 3.0])
    points = u * axes
    return jg.GraspObject.from_points(points, -points / axes**2, np.zeros(3))


@pytest.mark.parametrize("make", [lambda: jg.load_object("knight"), half_ellipsoid])
def test_a_kept_feasibility_answer_is_the_lp_answer(cache_on, make, monkeypatch):
    obj, model = make(), jg.ContactModel(7)
    answer = alg1.fc_possible(obj, model)
    assert alg1._fc_possible_kept(obj, model) == answer
    (path,) = (cache_on / "fc_possible").iterdir()
    with monkeypatch.context() as m:  # from the file now: no LP
        m.setattr(alg1, "fc_possible", lambda *_: pytest.fail("the LP ran again"))
        assert alg1._fc_possible_kept(obj, model) == answer
        assert alg1._fc_possible_kept(make(), model) == answer  # the same object loaded again
    path.write_bytes(b"not an npz")
    assert alg1._fc_possible_kept(obj, model) == answer
    # friction changes the wrenches: another answer, another file
    alg1._fc_possible_kept(obj, jg.ContactModel(4, mu=0.5, cone_edges=6))
    assert len(list((cache_on / "fc_possible").iterdir())) == 2


def test_no_fc_possible_from_the_cache_as_from_the_lp(cache_on):
    obj = half_ellipsoid()
    for _ in range(2):  # the LP, then the kept answer (a new object: no in-process memo)
        fc = jg.find_fc_grasps(half_ellipsoid(), jg.ContactModel(7), restarts=3)
        assert set(fc.status) == {"no_fc_possible"} and np.all(fc.grasps == -1)
    assert not alg1.fc_possible(obj, jg.ContactModel(7))


def test_the_command_runs_from_the_kept_object(tmp_path):
    """`jaxgrasp synth` twice on one mesh: the second run loads the kept object (no trimesh,
    no SciPy beyond its package) and gives the same result file."""
    env = dict(os.environ, JAXGRASP_CACHE=str(tmp_path / "cache"))
    code = (
        "import sys; from jaxgrasp._src.cli import main; status = main(sys.argv[1:])\n"
        "print(status, *(m in sys.modules for m in ('trimesh', 'scipy.optimize', 'scipy.linalg')),"
        " file=sys.stderr)"
    )
    outputs = []
    for run in range(2):
        out = tmp_path / f"run{run}.json"
        args = ["synth", "knight", "--restarts", "4", "--quiet", "--out", str(out)]
        done = subprocess.run(
            [sys.executable, "-c", code, *args], env=env, capture_output=True, text=True
        )
        assert done.returncode == 0, done.stderr
        outputs.append(done.stderr.strip().splitlines()[-1])
        assert out.exists()
    # (trimesh imports scipy.linalg; jaxlib's LAPACK no longer does: compilation._lapack_ready)
    assert outputs == ["0 True True True", "0 False False False"]
    first, second = (json.loads((tmp_path / f"run{r}.json").read_text()) for r in range(2))
    assert first["runs"] == second["runs"] and first["object"] == second["object"]


def test_object_cache_is_off_without_the_persistent_cache(monkeypatch):
    monkeypatch.setattr(compilation, "_TRACED_FOLDER", [None])
    assert type(jg.load_object("knight")) is jg.GraspObject
    assert object_cache._key("knight", [1, 2], None) is None  # refused later, not kept
