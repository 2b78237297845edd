"""Point clouds: file formats, estimated normals against sampled meshes, grasps checked by the
independent LP of tests/reference.py, bad clouds, read-only objects.

The true normal of a point sampled on a mesh is its triangle's inward face normal.
"""

import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
import trimesh
from reference import ref_cone_edges, ref_force_closure_lp, ref_wrenches

import jaxgrasp as jg
from jaxgrasp._src.objects import box_mesh

BANANA = os.path.join(
    os.path.dirname(os.path.abspath(__file__)),
    "..",
    "data",
    "meshes",
    "ycb",
    "011_banana",
    "textured.obj",
)

WITHIN_DEG = 15.0  # an estimated normal is right when within this of the true one, sign included
WITHIN_FRACTION = 0.95  # ... at this fraction of the points
INWARD_FRACTION = 0.99  # and points inward (positive dot with the true normal) at this fraction

# Points per cloud for the normal test. The knight's 4750 triangles are facets (29 % of its
# edges fold by more than 15°), the box has 1480 mm of right-angled edges: a neighbourhood that
# straddles a fold averages the two faces, so these need dense clouds to pass 95 %.
ACCURACY_COUNTS = {"knight": 300_000, "box": 100_000, "banana": 4000}
SMALL = 3000  # points per cloud for the format and grasp tests


def _mesh(name):
    if name == "knight":
        return jg.load_object("knight").mesh
    if name == "box":
        return box_mesh()
    mesh = trimesh.load(BANANA, force="mesh")
    with np.errstate(invalid="ignore"):  # trimesh casts NaN texture coordinates
        mesh.merge_vertices(merge_tex=True, merge_norm=True)
    return mesh


def _sample(name, count, seed=0):
    """(N, 3) points on the mesh and (N, 3) their true inward normals."""
    mesh = _mesh(name)
    points, faces = trimesh.sample.sample_surface_even(mesh, count, seed=seed)
    return np.asarray(points, np.float64), -np.asarray(mesh.face_normals, np.float64)[faces]


def _saved(folder, points, normals=None):
    """An .npz file of the points (and normals) in folder."""
    path = str(folder / f"cloud{len(os.listdir(folder))}.npz")
    np.savez(path, points=points, **({} if normals is None else {"normals": normals}))
    return path


def _load(path, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", jg.CenterWarning)
        return jg.load_object(path, **kwargs)


def write_ply(path, points, normals=None, *, binary=True):
    """A PLY file of vertices only (float64), written here rather than by trimesh."""
    data = points if normals is None else np.hstack([points, normals])
    names = ["x", "y", "z"] + ([] if normals is None else ["nx", "ny", "nz"])
    fmt = "binary_little_endian" if binary else "ascii"
    header = (
        f"ply\nformat {fmt} 1.0\ncomment a test cloud\nelement vertex {len(data)}\n"
        + "".join(f"property double {n}\n" for n in names)
        + "end_header\n"
    )
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        if binary:
            f.write(np.ascontiguousarray(data, "<f8").tobytes())
        else:
            np.savetxt(f, data, fmt="%.17g")


def write_text(path, points, normals=None, *, delimiter=" ", header=None):
    data = points if normals is None else np.hstack([points, normals])
    with open(path, "w") as f:
        if header:
            f.write(header + "\n")
        np.savetxt(f, data, fmt="%.17g", delimiter=delimiter)


# ------------------------------------------------------------------------------ estimated normals
@pytest.mark.parametrize("name", list(ACCURACY_COUNTS))
def test_estimated_normals_match_the_mesh(tmp_path, name):
    points, true = _sample(name, ACCURACY_COUNTS[name])
    np.savez(tmp_path / "cloud.npz", points=points)
    obj = _load(tmp_path / "cloud.npz")
    assert obj.normals_kind == "estimated (PCA, k=16)" and obj.mesh is None
    np.testing.assert_array_equal(obj.points, points)
    assert np.allclose(np.linalg.norm(obj.normals, axis=1), 1.0)
    dots = np.einsum("ij,ij->i", obj.normals, true)
    assert np.mean(dots > np.cos(np.radians(WITHIN_DEG))) >= WITHIN_FRACTION
    assert np.mean(dots > 0) >= INWARD_FRACTION


def test_each_component_is_oriented_by_its_farthest_point(tmp_path):
    """Two far-apart spheres: two graph components, each of whose normals must point inward."""
    rng = np.random.default_rng(1)
    u = rng.normal(size=(4000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    centres = np.where(np.arange(4000)[:, None] < 2500, [[0.0, 0, 0]], [[10.0, 3, 0]])
    radius = np.where(np.arange(4000) < 2500, 1.0, 0.5)[:, None]
    points = centres + radius * u
    obj = jg.load_object(_saved(tmp_path, points), center=[0, 0, 0])
    assert np.all(np.einsum("ij,ij->i", obj.normals, -u) > np.cos(np.radians(WITHIN_DEG)))


def test_duplicates_are_dropped_first_kept(tmp_path):
    points, _ = _sample("banana", 1000)
    rng = np.random.default_rng(0)
    # a point repeated more than k times would be a whole PCA neighbourhood by itself
    repeated = np.concatenate([points, points[rng.choice(1000, 300)], np.repeat(points[:1], 40, 0)])
    obj, ref = _load(_saved(tmp_path, repeated)), _load(_saved(tmp_path, points))
    np.testing.assert_array_equal(obj.points, points)
    np.testing.assert_array_equal(obj.normals, ref.normals)
    # with normals, a row is a duplicate only when its normal repeats too
    normals = -np.eye(3)[rng.integers(0, 3, len(points))]
    rows = np.concatenate([points, points[:10]]), np.concatenate([normals, -normals[:10]])
    given = _load(_saved(tmp_path, *rows))
    assert given.n_points == len(points) + 10 and given.normals_kind == "given"
    given = _load(
        _saved(
            tmp_path, np.concatenate([points, points[:10]]), np.concatenate([normals, normals[:10]])
        )
    )
    np.testing.assert_array_equal(given.points, points)
    np.testing.assert_array_equal(given.normals, -normals)


def test_fewer_points_than_k_use_all_others_and_too_few_for_the_fingers(tmp_path):
    points = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]])
    obj = _load(_saved(tmp_path, points))
    assert obj.normals_kind == "estimated (PCA, k=4)"
    with pytest.raises(jg.InputError, match="7 fingers") as err:
        jg.find_fc_grasps(obj, jg.ContactModel(7), restarts=1)
    assert "\n" not in str(err.value)


# ---------------------------------------------------------------------------------- file formats
@pytest.fixture(scope="module")
def small_cloud():
    points, true = _sample("knight", SMALL)
    # file normals point outward and need not be unit
    return points, -true * np.linspace(0.5, 3.0, len(points))[:, None]


FORMATS = {  # name: (file name, writer, has normals)
    "ply binary": ("c.ply", lambda p, p_, n: write_ply(p, p_), False),
    "ply binary normals": ("c.ply", lambda p, p_, n: write_ply(p, p_, n), True),
    "ply ascii": ("c.ply", lambda p, p_, n: write_ply(p, p_, binary=False), False),
    "ply ascii normals": ("c.ply", lambda p, p_, n: write_ply(p, p_, n, binary=False), True),
    "xyz": ("c.xyz", lambda p, p_, n: write_text(p, p_), False),
    "xyz normals": ("c.xyz", lambda p, p_, n: write_text(p, p_, n), True),
    "txt tabs header": (
        "c.TXT",
        lambda p, p_, n: write_text(p, p_, delimiter="\t", header="X Y Z"),
        False,
    ),
    "xyz comma header": ("c.xyz", lambda p, p_, n: write_text(p, p_, header="x, y, z"), False),
    "txt normals": ("c.txt", lambda p, p_, n: write_text(p, p_, n), True),
    "csv header": (
        "c.csv",
        lambda p, p_, n: write_text(p, p_, delimiter=",", header="x,y,z"),
        False,
    ),
    "csv normals header": (
        "c.csv",
        lambda p, p_, n: write_text(p, p_, n, delimiter=", ", header="x, y, z, nx, ny, nz"),
        True,
    ),
    "npz": ("c.npz", lambda p, p_, n: np.savez(p, points=p_), False),
    "npz normals": ("c.npz", lambda p, p_, n: np.savez(p, points=p_, normals=n), True),
}


@pytest.fixture(scope="module")
def estimated(small_cloud, tmp_path_factory):
    """The normals estimated from the small cloud's points, the reference for every format."""
    return _load(_saved(tmp_path_factory.mktemp("npz"), small_cloud[0])).normals


@pytest.mark.parametrize("fmt", list(FORMATS))
def test_formats_read_back(tmp_path, small_cloud, estimated, fmt):
    points, outward = small_cloud
    filename, write, has_normals = FORMATS[fmt]
    path = str(tmp_path / filename)
    write(path, points, outward)
    with pytest.warns(jg.CenterWarning, match="centroid"):
        obj = jg.load_object(path)
    assert obj.source == path and obj.mesh is None and obj.center_kind == "point centroid"
    np.testing.assert_array_equal(obj.points, points)
    np.testing.assert_allclose(obj.center, points.mean(axis=0), rtol=1e-12)
    if has_normals:
        assert obj.normals_kind == "given"
        expected = -outward / np.linalg.norm(outward, axis=1, keepdims=True)
        np.testing.assert_allclose(obj.normals, expected, rtol=0, atol=1e-15)
    else:
        assert obj.normals_kind == "estimated (PCA, k=16)"
        np.testing.assert_array_equal(obj.normals, estimated)


def test_float32_ply_from_trimesh(tmp_path, small_cloud):
    path = str(tmp_path / "t.ply")
    trimesh.PointCloud(small_cloud[0]).export(path)
    obj = _load(path, center=[0, 0, 0], normals_k=8)
    assert obj.normals_kind == "estimated (PCA, k=8)" and obj.center_kind == "given"
    np.testing.assert_array_equal(obj.points, small_cloud[0].astype(np.float32))


def test_pcd(tmp_path, small_cloud):
    pypcd4 = pytest.importorskip("pypcd4")
    points, outward = small_cloud
    path = str(tmp_path / "c.pcd")
    fields = ("x", "y", "z", "normal_x", "normal_y", "normal_z")
    pypcd4.PointCloud.from_points(np.hstack([points, outward]), fields, [np.float64] * 6).save(path)
    obj = _load(path)
    np.testing.assert_array_equal(obj.points, points)
    np.testing.assert_allclose(
        obj.normals, -outward / np.linalg.norm(outward, axis=1)[:, None], atol=1e-15
    )


def test_pcd_without_pypcd4_says_what_to_install(tmp_path, monkeypatch):
    path = tmp_path / "c.pcd"
    path.write_text("VERSION 0.7\n")
    monkeypatch.setitem(sys.modules, "pypcd4", None)  # import pypcd4 raises ImportError
    with pytest.raises(jg.InputError, match="pip install pypcd4"):
        jg.load_object(path)


def test_a_ply_with_faces_is_still_a_mesh(tmp_path):
    path = str(tmp_path / "box.ply")
    box_mesh().export(path)
    obj, ref = jg.load_object(path), jg.load_object("box")
    assert obj.normals_kind == "face normals" and obj.mesh is not None
    assert obj.center_kind == "center of mass" and obj.n_points == 1628
    np.testing.assert_allclose(obj.points, ref.points, atol=1e-9)
    np.testing.assert_allclose(obj.normals, ref.normals, atol=1e-12)


# ------------------------------------------------------------------------ grasps on a file cloud
@pytest.mark.parametrize(
    "model",
    [jg.ContactModel(7), jg.ContactModel(4, mu=0.5, cone_edges=8)],
    ids=["frictionless", "friction"],
)
def test_grasps_on_a_cloud_are_force_closure_by_the_lp(tmp_path, small_cloud, model):
    path = str(tmp_path / "c.ply")
    write_ply(path, small_cloud[0])
    obj = _load(path)
    res = jg.synthesize(obj, model, restarts=4, seed=0)
    assert res.fc.found.any()
    # The reference's own cone (any phase) inscribed in the model's: FC with it implies FC
    # with every linearisation of the same cone by m edges, jaxgrasp's included.
    mu = model.mu * np.cos(np.pi / model.cone_edges)
    for r in np.flatnonzero(res.fc.found):
        g = np.asarray(res.opt.grasps[r])
        edges = ref_cone_edges(obj.normals[g], mu, model.cone_edges)
        W = ref_wrenches(obj.points[g], edges, obj.center, obj.torque_scale)
        assert ref_force_closure_lp(W), f"restart {r}: {g} is not force closure"


# ------------------------------------------------------------------------------------ bad clouds
def _tetra(n=40, seed=0):
    return np.random.default_rng(seed).normal(size=(n, 3))


def _bad(tmp_path, case):
    p = _tetra()
    path = tmp_path / {"npz": "c.npz", "ply": "c.ply", "csv": "c.csv"}.get(case.split()[0], "c.xyz")
    if case == "empty":
        path.write_text("")
    elif case == "header only":
        path.write_text("x y z\n# nothing else\n")
    elif case in ("NaN", "inf"):
        p[7, 1] = np.nan if case == "NaN" else np.inf
        write_text(path, p)
    elif case == "plane":
        write_text(path, np.c_[p[:, :2], 0.5 - p[:, 0] - p[:, 1]])
    elif case == "line":
        write_text(path, np.outer(p[:, 0], [1.0, 2.0, 3.0]))
    elif case == "duplicates only":
        write_text(path, np.tile(p[:3], (10, 1)))
    elif case == "zero normal":
        n = p.copy()
        n[5] = 0.0
        write_text(path, p, n)
    elif case == "four columns":
        write_text(path, np.c_[p, p[:, 0]])
    elif case == "ragged rows":
        path.write_text("0 0 0\n1 0 0\n0 1 0 5\n0 0 1\n")
    elif case == "second header":
        path.write_text("x y z\nand more words\n0 0 0\n")
    elif case == "csv text":
        path.write_text("0,0,0\n1,0,0\n0,one,0\n0,0,1\n")
    elif case == "npz without points":
        np.savez(path, xyz=p)
    elif case == "npz mismatched normals":
        np.savez(path, points=p, normals=p[:-1])
    elif case == "npz 2 columns":
        np.savez(path, points=p[:, :2])
    elif case == "npz no points":
        np.savez(path, points=np.zeros((0, 3)))
    elif case == "npz not a zip":
        path.write_text("hello\n")
    elif case == "ply truncated":
        write_ply(path, p)
        path.write_bytes(path.read_bytes()[:-100])
    elif case == "ply no vertices":
        write_ply(path, p[:0])
    return str(path)


BAD = {
    "empty": "is empty",
    "header only": "no points",
    "NaN": "NaN or infinite",
    "inf": "NaN or infinite",
    "plane": "plane",
    "line": "line",
    "duplicates only": "only 3 distinct",
    "zero normal": "zero length",
    "four columns": "4 columns",
    "ragged rows": "cannot read",
    "second header": "cannot read",
    "csv text": "cannot read",
    "npz without points": "no 'points'",
    "npz mismatched normals": "39 normals for 40 points",
    "npz 2 columns": r"\(40, 2\)",
    "npz no points": "no points",
    "npz not a zip": "not an .npz",
    "ply truncated": "cannot read",
    "ply no vertices": "no points",
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_clouds_raise_one_line(tmp_path, case):
    with pytest.raises(jg.InputError, match=BAD[case]) as err:
        _load(_bad(tmp_path, case))
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("normals_k", [1, 2.5, True, "16"])
def test_bad_normals_k(tmp_path, normals_k):
    with pytest.raises(jg.InputError, match="normals_k"):
        _load(_saved(tmp_path, _tetra()), normals_k=normals_k)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "jaxgrasp", *args], capture_output=True, text=True)


@pytest.mark.parametrize("case", ["plane", "NaN", "npz without points", "five points"])
def test_cli_bad_cloud_is_one_line_and_status_2(tmp_path, case):
    if case == "five points":
        path = str(tmp_path / "five.xyz")
        write_text(path, np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]]))
    else:
        path = _bad(tmp_path, case)
    run = _cli("synth", path, "--restarts", "1", "--center", "0,0,0")
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("jaxgrasp: error: "), run.stderr


# ------------------------------------------------------------------------------------- read-only
def test_object_arrays_are_read_only_copies(tmp_path):
    p = _tetra()
    n = -p / np.linalg.norm(p, axis=1, keepdims=True)
    c = np.zeros(3)
    given = jg.GraspObject.from_points(p, n, c)
    p[0], c[0] = 99.0, 99.0  # the caller's arrays are not the object's
    assert given.points[0, 0] != 99.0 and given.center[0] == 0.0
    for obj in (given, _load(_saved(tmp_path, _tetra())), jg.load_object("box")):
        for array in (obj.points, obj.normals, obj.center):
            with pytest.raises(ValueError):
                array[0] = 1.0
