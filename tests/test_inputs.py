"""Bad input: one clear InputError from the library, exit status 2 and one line from the command."""

import subprocess
import sys
import warnings

import numpy as np
import pytest
import trimesh
from conftest import YCB
from reference import KNIGHT_STL

import jaxgrasp as jg


def _bad_files(tmp_path):
    empty = tmp_path / "empty.stl"
    empty.write_bytes(b"")
    text = tmp_path / "notes.stl"
    text.write_text("this is not a mesh\n" * 20)
    nan = tmp_path / "nan.obj"
    nan.write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    flat = tmp_path / "flat.obj"
    flat.write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")
    return {
        "missing": tmp_path / "missing.stl",
        "empty": empty,
        "not a mesh": text,
        "NaN coordinates": nan,
        "no area": flat,
        "directory": tmp_path,
    }


@pytest.mark.parametrize(
    "case", ["missing", "empty", "not a mesh", "NaN coordinates", "no area", "directory"]
)
def test_bad_files(tmp_path, case):
    with pytest.raises(jg.InputError):
        jg.load_object(_bad_files(tmp_path)[case])


def test_infinite_points_and_bad_clouds():
    p = np.random.default_rng(0).normal(size=(10, 3))
    with pytest.raises(jg.InputError):
        jg.GraspObject.from_points(np.where(np.arange(10)[:, None] == 3, np.inf, p), p, np.zeros(3))
    with pytest.raises(jg.InputError):
        jg.GraspObject.from_points(p, p[:5], np.zeros(3))
    with pytest.raises(jg.InputError):
        jg.GraspObject.from_points(p, np.zeros_like(p), np.zeros(3))
    with pytest.raises(jg.InputError):
        jg.GraspObject.from_points(p, p, [0, 0])
    with pytest.raises(jg.InputError):
        jg.GraspObject.from_points(p, p, np.zeros(3), torque_scale=-1)
    with pytest.raises(jg.InputError):
        jg.load_object(42)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(fingers=6),
        dict(fingers=2, mu=0.3),
        dict(mu=-0.1),
        dict(mu=float("nan")),
        dict(fingers=4, mu=0.2, cone_edges=2),
        dict(fingers=7.5),
    ],
)
def test_bad_models(kwargs):
    with pytest.raises(jg.InputError):
        jg.ContactModel(**kwargs)


def test_input_error_is_value_error():
    assert issubclass(jg.InputError, ValueError)


@pytest.mark.parametrize("restarts", [0, -3, 2.5])
def test_bad_restarts(knight, restarts):
    with pytest.raises(jg.InputError):
        jg.find_fc_grasps(knight, jg.ContactModel(7), restarts=restarts)
    with pytest.raises(jg.InputError):
        jg.synthesize(knight, jg.ContactModel(7), restarts=restarts)


@pytest.mark.parametrize(
    "grasp",
    [
        [0, 1, 2, 3, 4, 5, 4750],
        [0, 1, 2, 3, 4, 5, -1],
        [0, 1, 2, 3, 4, 5, 5],
        [0, 1, 2, 3, 4, 5],
        [0.5, 1, 2, 3, 4, 5, 6],
    ],
)
def test_bad_contacts(knight, grasp):
    model = jg.ContactModel(7)
    with pytest.raises(jg.InputError):
        jg.quality(knight, model, grasp)
    with pytest.raises(jg.InputError):
        jg.optimize(knight, model, [grasp])


def test_bad_options(knight):
    model = jg.ContactModel(7)
    with pytest.raises(jg.InputError):
        jg.find_fc_grasps(knight, model, restarts=2, mode="some")
    with pytest.raises(jg.InputError):
        jg.optimize(knight, model, [[0, 1, 2, 3, 4, 5, 6]], strategy="worst")
    with pytest.raises(jg.InputError):
        jg.synthesize(knight, model, restarts=2, initial="worst")


def test_too_few_points():
    p = np.random.default_rng(0).normal(size=(5, 3))
    obj = jg.GraspObject.from_points(p, -p, np.zeros(3))
    with pytest.raises(jg.InputError):
        jg.find_fc_grasps(obj, jg.ContactModel(7), restarts=1)


def test_non_watertight_mesh_states_its_centre():
    path = YCB["025_mug"]
    with pytest.warns(jg.CenterWarning, match="surface centroid"):
        obj = jg.load_object(path)
    assert obj.center_kind == "surface centroid"
    mesh = trimesh.load(path, force="mesh")
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    a = mesh.area_faces
    assert np.allclose(obj.center, (a @ mesh.triangles_center) / a.sum())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        given = jg.load_object(path, center=[0, 0, 0.05])
    assert given.center_kind == "given" and np.allclose(given.center, [0, 0, 0.05])
    res = jg.synthesize(obj, jg.ContactModel(7), restarts=2, seed=0)
    assert res.fc.found.all() and np.all(res.opt.quality > 0)


def test_watertight_scan_uses_centre_of_mass():
    obj = jg.load_object(YCB["011_banana"])
    assert obj.center_kind == "center of mass"


def test_builtin_objects():
    box = jg.load_object("box")
    assert box.n_points == 1628 and box.center_kind == "center of mass"
    assert np.allclose(box.center, 0)
    # inward normals: from every centroid, a step along the normal goes inside the box
    inside = box.points + 1.0 * box.normals
    assert np.all(np.abs(inside) < np.array([95, 65, 25]))
    knight = jg.load_object("knight")
    assert knight.n_points == 4750 and knight.center_kind == "center of mass"
    mesh = trimesh.load(KNIGHT_STL)
    assert np.allclose(knight.center, mesh.center_mass)
    assert knight.torque_scale == pytest.approx(
        np.linalg.norm(knight.points - knight.center, axis=1).max()
    )
    assert np.allclose(np.linalg.norm(knight.normals, axis=1), 1)
    # outward face normals of a positive-volume mesh, reversed
    assert mesh.volume > 0 and np.allclose(knight.normals, -mesh.face_normals)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "jaxgrasp", *args], capture_output=True, text=True)


@pytest.mark.parametrize(
    "args",
    [
        ["synth", "no/such/file.stl"],
        ["synth", "knight", "--fingers", "5"],
        ["synth", "knight", "--mu", "-1"],
        ["synth", "knight", "--restarts", "0"],
        ["synth", "knight", "--mu", "0.2", "--cone-edges", "2"],
        ["synth", "knight", "--center", "1,2"],
        ["quality", "knight", "--contacts", "1,2,3,4,5,6,99999"],
        ["quality", "knight", "--contacts", "1,1,2,3,4,5,6"],
        ["quality", "knight", "--contacts", "a,b"],
        ["synth", "box", "--torque-scale", "-2"],
    ],
)
def test_cli_bad_input_is_one_line_and_status_2(args):
    run = _cli(*args)
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("jaxgrasp: error: "), run.stderr
    assert "Traceback" not in run.stderr


def test_cli_bad_file(tmp_path):
    for path in _bad_files(tmp_path).values():
        run = _cli("synth", str(path))
        assert run.returncode == 2 and len(run.stderr.strip().splitlines()) == 1, run.stderr


def test_cli_synth_and_quality(tmp_path):
    out = tmp_path / "r.json"
    run = _cli("synth", "box", "--restarts", "3", "--seed", "1", "--out", str(out))
    assert run.returncode == 0, run.stderr
    assert "restarts with an FC grasp: 3/3" in run.stdout and "compile" in run.stdout
    import json

    final = json.loads(out.read_text())["runs"][0]["final"]
    run = _cli("quality", "box", "--contacts", ",".join(map(str, final["contacts"])))
    assert run.returncode == 0, run.stderr
    assert float(run.stdout.split()[1]) == pytest.approx(final["quality"], rel=1e-9)
