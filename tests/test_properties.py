"""Property-based tests: any mesh or point cloud either fails cleanly or gives certified grasps.

The contract tested, over random and deliberately degenerate inputs drawn by Hypothesis (convex
hulls, triangle soups with repeated and zero-area triangles, flat, collinear, tiny, huge and NaN
meshes; point clouds that are empty, all one point, on a line or a plane, with zero or NaN
normals): every input either

- raises jg.InputError, whose message is one non-empty line (what the command prints), or
- loads as a well-formed object, and then every restart of jg.synthesize that reports an FC
  grasp has both its initial and its optimised grasp certified force closure by the independent
  LP of tests/reference.py, with quality >= initial quality > 0; and jg.is_force_closure agrees
  with the LP on random grasps.

No other exception may escape (a QhullError, a LinAlgError, an IndexError, ...), and no call may
hang. The examples are derandomised, so CI runs the same inputs every time.

JAX compiles a kernel per number of points, so the objects given to synthesize are kept to a few
sizes (SIZES): a loaded mesh with another number of triangles is cut down to an evenly spread
subset of them, of the largest size in SIZES it reaches.

After the properties, plain regression tests hold the minimal inputs they found, each named for
what it must do.
"""

import contextlib
import signal
import warnings

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, Phase, currently_in_test_context, event, given, note, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from reference import contact_wrenches, ref_cone_edges_ok, ref_force_closure_lp, ref_wrenches

import jaxgrasp as jg

# The numbers of points synthesize sees (each costs a compilation per model): 3 is the fewest
# any model takes, 7 leaves seven frictionless fingers a single grasp.
SIZES = (3, 7, 12, 40)
CLOUD_SIZES = SIZES[::-1] + (2, 1, 0)  # below 3 every model must refuse the object

MODELS = (
    jg.ContactModel(7),
    jg.ContactModel(4, mu=0.5, cone_edges=4),
    jg.ContactModel(3, mu=0.5, cone_edges=4),
)
MODEL_IDS = ("frictionless-7", "friction-4", "friction-3")

# Kept small so that each example is fast: the contract holds at any iteration limit.
SYNTH = dict(restarts=2, max_iter_fc=20, max_iter_opt=5)
RANDOM_GRASPS = 3  # random (mostly non-FC) grasps per example compared with the LP
HANG_S = 120  # far above one example's worst case, compilation included

# No database and no explain phase: the same examples every run, and a failure reported (shrunk)
# without the extra minute the explain phase takes here.
PROPERTY_SETTINGS = dict(
    deadline=None,
    derandomize=True,
    database=None,
    phases=[Phase.explicit, Phase.generate, Phase.shrink],
    suppress_health_check=[HealthCheck.too_slow],
)

# The library's tolerances are relative, so the scale must not matter. (Hypothesis favours the
# first entry of a sampled_from, so in every list here the ordinary case comes first.)
SCALES = (1.0, 1e6, 1e-6, 1e-9)


# ------------------------------------------------------------------------------------ helpers
def record(what):
    """A Hypothesis event (its statistics say what the examples covered); the checks below also
    serve the plain regression tests, where there are no events."""
    if currently_in_test_context():
        event(what)


def assert_one_line(error):
    """An InputError's message is one non-empty line (the command prints it after 'error: ')."""
    message = str(error)
    assert message.strip(), f"{type(error).__name__} with an empty message"
    assert len(message.splitlines()) == 1, f"multi-line message: {message!r}"


@contextlib.contextmanager
def no_hang(seconds=HANG_S):
    """Fails the example (a TimeoutError, not an InputError) if the body runs too long."""

    def on_alarm(signum, frame):
        raise TimeoutError(f"no result after {seconds} s: a hang")

    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def lp_wrenches(obj, model, grasp):
    """(n*m, 6) wrenches of a grasp built by the reference. Frictional cones use the library's
    edge directions (the reference's own tangent basis would rotate the pyramid), after checking
    that they are a proper linearised cone about each normal; the LP is the independent part."""
    grasp = np.asarray(grasp)
    points, normals = obj.points[grasp], obj.normals[grasp]
    if not model.frictional:
        return contact_wrenches(points, normals, obj.center, obj.torque_scale).reshape(-1, 6)
    edges = np.asarray(jg.force_directions(obj, model, grasp))
    assert edges.shape == (len(grasp), model.cone_edges, 3)
    assert ref_cone_edges_ok(normals, edges, model.mu), f"bad cone edges at contacts {grasp}"
    return ref_wrenches(points, edges, obj.center, obj.torque_scale)


def check_object(obj):
    """A loaded object is well formed: finite points, unit normals, a finite centre, rho > 0."""
    n = obj.n_points
    assert n >= 1 and obj.points.shape == (n, 3) and obj.normals.shape == (n, 3)
    assert np.all(np.isfinite(obj.points)) and np.all(np.isfinite(obj.center))
    assert obj.center.shape == (3,)
    np.testing.assert_allclose(np.linalg.norm(obj.normals, axis=1), 1.0, atol=1e-9)
    assert np.isfinite(obj.torque_scale) and obj.torque_scale > 0


def check_synthesis(obj, model, seed, options):
    """The contract of synthesize on a loaded object (see the module docstring); options: its
    strategy, initial and mode."""
    if obj.n_points < model.fingers:
        with pytest.raises(jg.InputError) as info:
            jg.synthesize(obj, model, seed=seed, **options, **SYNTH)
        assert_one_line(info.value)
        record("too few points: InputError")
        return
    try:
        res = jg.synthesize(obj, model, seed=seed, **options, **SYNTH)
    except jg.InputError as error:  # allowed by the contract, but worth seeing in the statistics
        assert_one_line(error)
        record(f"synthesize refused {obj.n_points} points")
        return
    found = np.asarray(res.fc.found)
    record(f"{model.fingers} fingers, restarts with an FC grasp: {int(found.sum())}/{len(found)}")
    for r in range(len(found)):
        if not found[r]:
            continue
        for what, grasp in (("initial", res.initial[r]), ("optimised", res.opt.grasps[r])):
            assert len(set(np.asarray(grasp).tolist())) == model.fingers, (what, grasp)
            assert ref_force_closure_lp(lp_wrenches(obj, model, grasp)), (
                f"restart {r}: {what} grasp {np.asarray(grasp).tolist()} reported FC, "
                f"the LP says it is not"
            )
        q0, q1 = float(res.opt.initial_quality[r]), float(res.opt.quality[r])
        assert q1 >= q0 > 0, f"restart {r}: qualities initial {q0!r}, final {q1!r}"

    # Random grasps, mostly not FC: the library's test must agree with the LP on them too.
    rng = np.random.default_rng(seed)
    grasps = np.array(
        [rng.choice(obj.n_points, model.fingers, replace=False) for _ in range(RANDOM_GRASPS)]
    )
    closure = np.asarray(jg.is_force_closure(obj, model, grasps))
    assert closure.shape == (RANDOM_GRASPS,)
    for grasp, fc in zip(grasps, closure):
        assert bool(fc) == ref_force_closure_lp(lp_wrenches(obj, model, grasp)), (
            f"is_force_closure says {bool(fc)} for grasp {grasp.tolist()}, the LP disagrees"
        )


def fixed_size(obj):
    """obj itself when its number of points is in SIZES, else an evenly spread subset of its
    points of the largest size in SIZES below it (same centre and torque scale)."""
    smaller = [s for s in SIZES if s <= obj.n_points]
    if obj.n_points in SIZES or not smaller:
        return obj
    keep = np.round(np.linspace(0, obj.n_points - 1, smaller[-1])).astype(int)
    return jg.GraspObject.from_points(
        obj.points[keep],
        obj.normals[keep],
        obj.center,
        torque_scale=obj.torque_scale,
        source=obj.source,
    )


# --------------------------------------------------------------------------------- strategies
# Coordinates in [-1, 1], often on a coarse grid, so that coincident vertices, repeated and
# zero-area triangles and coplanar points come up often, not only after shrinking.
unit_floats = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
coordinates = st.one_of(unit_floats, st.sampled_from([-1.0, -0.5, 0.0, 0.5, 1.0]))


def xyz_arrays(n, elements=coordinates):
    """(n, 3) arrays: two times in three uniform in the cube, once Hypothesis' own floats (they
    favour 0, +-1 and other edge values, which make most objects degenerate)."""
    uniform = st.integers(0, 2**32 - 1).map(
        lambda s: np.random.default_rng(s).uniform(-1.0, 1.0, (n, 3))
    )
    # fill=nothing: otherwise most elements of a large array repeat one value.
    drawn = hnp.arrays(np.float64, (n, 3), elements=elements, fill=st.nothing())
    return st.one_of(uniform, uniform, drawn)


@st.composite
def convex_hull_meshes(draw):
    """(vertices, faces) of the convex hull of 8 to 40 random points; when the points are too
    flat for a hull (Qhull fails on them), a strip of triangles over them instead."""
    k = draw(st.integers(8, 40))
    points = draw(xyz_arrays(k, unit_floats))
    try:
        hull = trimesh.convex.convex_hull(points)
        if len(hull.faces):
            return np.array(hull.vertices), np.array(hull.faces)
    except Exception:  # Qhull's errors on flat input are the test's own, not the library's
        pass
    return points, np.stack([np.arange(k - 2), np.arange(1, k - 1), np.arange(2, k)], axis=1)


@st.composite
def triangle_soups(draw):
    """(vertices, faces) of random triangles over random vertices: non-manifold, open, with
    repeated triangles and triangles with a repeated vertex (zero area)."""
    n_vertices = draw(st.integers(3, 30))
    vertices = draw(xyz_arrays(n_vertices))
    n_faces = draw(st.integers(1, 40))
    uniform = st.integers(0, 2**32 - 1).map(
        lambda s: np.random.default_rng(s).integers(0, n_vertices, (n_faces, 3))
    )
    drawn = hnp.arrays(
        np.int64, (n_faces, 3), elements=st.integers(0, n_vertices - 1), fill=st.nothing()
    )
    faces = draw(st.one_of(uniform, drawn))
    return vertices, faces


@st.composite
def meshes(draw):
    """A trimesh.Trimesh from a hull or a soup, possibly inside out or with some faces flipped,
    flattened onto z = 0, made collinear, with a few NaN or infinite vertices, scaled and moved
    off the origin."""
    vertices, faces = draw(st.one_of(convex_hull_meshes(), triangle_soups()))
    vertices = np.array(vertices, dtype=np.float64)
    shape = draw(
        st.sampled_from(
            [
                "as drawn",
                "as drawn",
                "inside out",
                "some flipped",
                "flat",
                "collinear",
                "non-finite",
            ]
        )
    )
    if shape == "inside out":  # every normal points in: the library must turn it round
        faces = faces[:, ::-1]
    elif shape == "some flipped":  # inconsistent winding: some face normals point in
        flip = draw(hnp.arrays(bool, len(faces), fill=st.nothing()))
        faces = np.where(flip[:, None], faces[:, ::-1], faces)
    elif shape == "flat":
        vertices[:, 2] = 0.0
    elif shape == "collinear":
        vertices = vertices[:, :1] * np.array([[1.0, 2.0, -3.0]])
    elif shape == "non-finite":
        rows = draw(st.lists(st.integers(0, len(vertices) - 1), min_size=1, max_size=3))
        vertices[rows, draw(st.integers(0, 2))] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    scale = draw(st.sampled_from(SCALES))
    offset = draw(st.sampled_from([0.0, 0.0, 10.0]))
    record(f"mesh: {shape}, scale {scale:g}")
    vertices = (vertices + offset) * scale
    # Exact values (a Trimesh's repr shows only its shapes), for a failure to be reproducible.
    note(f"vertices = np.array({vertices.tolist()!r})\nfaces = np.array({faces.tolist()!r})")
    # process=False: the library, not the test, decides how to clean the mesh up.
    return trimesh.Trimesh(vertices, faces, process=False)


@st.composite
def ellipsoid_surfaces(draw, n):
    """n points on a random triaxial ellipsoid with their analytic inward normals: an object
    that force-closure grasps exist on (with enough, well spread points)."""
    directions = draw(xyz_arrays(n, unit_floats))
    length = np.linalg.norm(directions, axis=1, keepdims=True)
    directions = np.where(length > 1e-6, directions / np.maximum(length, 1e-300), [0.0, 0.0, 1.0])
    # Distinct axes mostly: on a sphere every normal passes through the centre (no torque), and
    # Hypothesis' floats often repeat a value.
    uniform_axes = st.integers(0, 2**32 - 1).map(
        lambda s: np.random.default_rng(s).uniform(0.2, 1.0, 3)
    )
    axes = np.array(
        draw(st.one_of(uniform_axes, uniform_axes, st.tuples(*[st.floats(0.2, 1.0)] * 3)))
    )
    points = directions / np.sqrt(np.sum((directions / axes) ** 2, axis=1, keepdims=True))
    gradient = points / axes**2  # outward
    return points, -gradient / np.linalg.norm(gradient, axis=1, keepdims=True)


@st.composite
def point_clouds(draw):
    """(points, normals, center, expect_error) for GraspObject.from_points: surface-like and
    random clouds, and degenerate ones (all one point, on a line, on a plane), with normals
    that may be parallel, zero or NaN, and centres at the origin, the centroid, a point of the
    cloud or anywhere. expect_error: the input is one from_points must refuse."""
    n = draw(st.sampled_from(CLOUD_SIZES))
    shape = draw(st.sampled_from(["ellipsoid"] * 3 + ["random", "one point", "line", "plane"]))
    if shape == "ellipsoid" and n:
        points, normals = draw(ellipsoid_surfaces(n))
    else:
        points, normals = draw(xyz_arrays(n)), draw(xyz_arrays(n))
        if shape == "one point":
            points[:] = points[:1]
        elif shape == "line":
            points = points[:, :1] * np.array([[0.3, -1.0, 2.0]])
        elif shape == "plane":
            points[:, 2] = 0.0
    normals_kind = draw(st.sampled_from(["as drawn"] * 3 + ["parallel", "zero", "NaN"]))
    if normals_kind == "parallel":
        normals[:] = [0.0, 0.0, 1.0]
    elif normals_kind in ("zero", "NaN") and n:
        row = draw(st.integers(0, n - 1))
        normals[row] = 0.0 if normals_kind == "zero" else np.nan
    centre_kind = draw(st.sampled_from(["origin", "centroid", "a point", "anywhere"]))
    if centre_kind == "centroid" and n:
        center = points.mean(axis=0)
    elif centre_kind == "a point" and n:
        center = points[0].copy()
    elif centre_kind == "anywhere":
        center = np.array(draw(st.tuples(*[unit_floats] * 3)))
    else:
        center = np.zeros(3)
    scale = draw(st.sampled_from(SCALES))
    record(f"cloud: {shape}, {n} points, normals {normals_kind}, centre {centre_kind}")
    expect_error = (
        n == 0
        or normals_kind in ("zero", "NaN")
        or bool(np.any(np.linalg.norm(normals, axis=1) < 1e-12))
        or not np.any(np.linalg.norm(points - center, axis=1) > 0)
    )
    points, center = points * scale, center * scale
    note(
        f"points = np.array({points.tolist()!r})\nnormals = np.array({normals.tolist()!r})\n"
        f"center = np.array({center.tolist()!r})"
    )
    return points, normals, center, expect_error


models = st.sampled_from(MODELS)
seeds = st.integers(0, 2**31 - 1)
# synthesize's choices (each of its values must keep the contract); the defaults first.
synthesis_options = st.fixed_dictionaries(
    {
        "strategy": st.sampled_from(["best", "first"]),
        "initial": st.sampled_from(["random", "best"]),
        "mode": st.sampled_from(["any", "all"]),
    }
)
# load_object's centre: the default (centre of mass or surface centroid), or any given point.
mesh_centres = st.one_of(st.none(), st.none(), st.tuples(*[unit_floats] * 3))


# ------------------------------------------------------------------------------------- tests
def check_mesh(mesh, center, model, seed, options):
    """The contract for one mesh: load_object refuses it with one InputError line, or loads a
    well-formed object on which synthesize keeps its contract."""
    finite = bool(np.all(np.isfinite(mesh.vertices)))
    with no_hang(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # non-watertight meshes warn (CenterWarning)
        try:
            obj = jg.load_object(mesh, center=center)
        except jg.InputError as error:
            assert_one_line(error)
            record("mesh refused: InputError")
            return
        assert finite, "a mesh with NaN or infinite vertices was loaded"
        check_object(obj)
        check_synthesis(fixed_size(obj), model, seed, options)


def check_cloud(points, normals, center, expect_error, model, seed, options):
    """The contract for one point cloud, as check_mesh; expect_error: from_points must refuse."""
    with no_hang(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            obj = jg.GraspObject.from_points(points, normals, center)
        except jg.InputError as error:
            assert_one_line(error)
            record("cloud refused: InputError")
            return
        assert not expect_error, "from_points accepted a cloud it must refuse"
        check_object(obj)
        check_synthesis(obj, model, seed, options)


@settings(max_examples=100, **PROPERTY_SETTINGS)
@given(mesh=meshes(), center=mesh_centres, model=models, seed=seeds, options=synthesis_options)
def test_random_meshes_fail_cleanly_or_give_certified_grasps(mesh, center, model, seed, options):
    """load_object on any mesh: one InputError line, or an object whose synthesized FC grasps
    the LP certifies."""
    check_mesh(mesh, center, model, seed, options)


@settings(max_examples=100, **PROPERTY_SETTINGS)
@given(cloud=point_clouds(), model=models, seed=seeds, options=synthesis_options)
def test_random_point_clouds_fail_cleanly_or_give_certified_grasps(cloud, model, seed, options):
    """GraspObject.from_points on any cloud: one InputError line (always, for no points, zero or
    NaN normals, or every point on the centre), or an object whose synthesized FC grasps the LP
    certifies."""
    check_cloud(*cloud, model, seed, options)


# ------------------------------------------------------------------------------- regressions
# Minimal inputs the properties above found, written down so that each stays tested by name
# (exact floats: each failure depends on its rounding).
DEFAULTS = dict(strategy="best", initial="random", mode="any")


def _tiny_tetrahedron():
    """A closed tetrahedron 1e-7 across: trimesh gives a zero face normal where the cross
    product of a triangle's edges is below its absolute 1e-13, while load_object's area filter
    is relative (1e-12 of the largest area), so all four triangles are kept with zero normals."""
    vertices = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return trimesh.Trimesh(vertices * 1e-7, faces, process=False)


def _collinear_triangles():
    """Three triangles over four collinear points at the unit scale: their areas are rounding
    noise (2e-17 to 5e-16), not 0, so the relative area filter keeps them all (the mesh should
    have 'no surface area'), with zero normals."""
    t = np.array([-0.38, -0.15, 0.66, -0.18])
    vertices = t[:, None] * np.array([[1.0, 2.0, -3.0]])
    return trimesh.Trimesh(vertices, [[0, 1, 2], [1, 2, 3], [0, 1, 3]], process=False)


ZERO_NORMAL_MESHES = {
    "tiny tetrahedron": _tiny_tetrahedron,
    "collinear triangles": _collinear_triangles,
}


@pytest.mark.parametrize("name", ZERO_NORMAL_MESHES)
def test_meshes_load_with_unit_normals_or_not_at_all(name):
    """Both used to load with every normal (0, 0, 0); now a degenerate triangle is dropped, and
    an object must have unit normals or be refused with one line."""
    check_mesh(ZERO_NORMAL_MESHES[name](), None, MODELS[2], 0, DEFAULTS)


@pytest.mark.parametrize("model", MODELS[1:], ids=MODEL_IDS[1:])
@pytest.mark.parametrize("name", ZERO_NORMAL_MESHES)
def test_zero_normals_raise_no_linalg_error(name, model):
    """Friction cones about zero normals were NaN, and numpy's LinAlgError ('SVD did not
    converge', from the rank test in Algorithm 1's fc_possible) escaped from synthesize: now
    the mesh is refused with one line, or loads and synthesises cleanly."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            obj = jg.load_object(ZERO_NORMAL_MESHES[name]())
        except jg.InputError as error:
            assert_one_line(error)
            return
    check_synthesis(obj, model, 0, DEFAULTS)


def _mesh_object(vertices, faces, center=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return jg.load_object(
            trimesh.Trimesh(np.array(vertices), np.array(faces), process=False), center=center
        )


def test_optimize_without_a_swap_keeps_its_quality():
    """The hull of 8 random points in the unit cube (12 triangles, watertight). From this FC
    grasp (restart 0 of synthesize(obj, ContactModel(7), restarts=2, seed=0)) Algorithm 2 made
    no swap, yet reported a final quality below the initial one, 0.042955289952009236 <
    0.04295528995200927: the initial quality came from Algorithm 2's own inverse, the final one
    from the quality kernel. Both now come from the quality kernel."""
    vertices = [
        [0.023643249400513433, 0.9009273926518706, -0.7116807745607325],
        [0.8972988942744877, -0.3763370959790291, -0.1533471020548487],
        [0.6554051876408835, -0.18160172726167745, 0.09918737534611899],
        [-0.9448817735138633, 0.5070262173496132, 0.07628662643855644],
        [-0.34053656700181567, 0.5768574068568086, -0.39361034141671003],
        [-0.09300422103869699, -0.7319166055056705, -0.19377402710574154],
        [-0.5930895186477008, -0.475373319116301, 0.5007293452601052],
        [-0.43918248402792015, -0.029618051136729884, 0.9614743996024773],
    ]
    faces = [
        [5, 0, 1],
        [3, 5, 6],
        [6, 5, 1],
        [7, 0, 3],
        [3, 6, 7],
        [7, 6, 1],
        [3, 0, 4],
        [4, 5, 3],
        [0, 5, 4],
        [1, 0, 2],
        [2, 7, 1],
        [0, 7, 2],
    ]
    obj, model = _mesh_object(vertices, faces), jg.ContactModel(7)
    grasp = [3, 1, 10, 6, 0, 9, 5]
    assert ref_force_closure_lp(lp_wrenches(obj, model, grasp))
    opt = jg.optimize(obj, model, [grasp])
    q0, q1 = float(opt.initial_quality[0]), float(opt.quality[0])
    assert q1 >= q0 > 0, f"initial {q0!r}, final {q1!r} after {opt.iterations[0]} swaps"


def test_optimize_never_swaps_a_contact_for_itself():
    """A triangle soup 2e-6 across with one triangle six times over (six equal contacts), its
    torques about a centre 1e6 times farther away: the grasp's simplex is ill-conditioned
    (quality 5.8e-9). Rounding put three of the grasp's own contacts (4, 8, 11) 5e-10 beyond its
    nearest facet (below -CLASSIFY_TOL), so Algorithm 2 'swapped' contact 4 for itself until
    max_iter: five iterations, the grasp unchanged, the history flat, and the final quality
    below the initial one by 4e-9 relative (with the default max_iter, 200 such iterations).
    Now a contact never replaces itself, and the optimiser stops there."""
    vertices = [
        [1.2597957489888834e-07, -9.291759174509195e-07, 6.630626819353002e-09],
        [3.856439973730452e-07, 2.0994688858295363e-07, -3.4178440116194927e-07],
        [3.568756788091498e-08, 1.5957372135202207e-07, 1.0132684290215943e-07],
        [6.540843974042376e-08, -2.947047298698018e-07, 9.463058146745677e-07],
        [5.62066623633344e-07, 4.5075238047588327e-07, -3.913470210704908e-07],
        [-8.448854263505911e-07, 3.1178515061228507e-07, -8.653127484715994e-07],
        [-5.958220828098817e-07, 2.5782774903462566e-07, 4.1203054847877605e-07],
        [2.0885528423541965e-07, 8.373432678441283e-07, 7.003620647899977e-07],
    ]
    faces = [
        [1, 0, 5],
        [0, 1, 2],
        [0, 1, 2],
        [2, 0, 1],
        [0, 7, 1],
        [0, 1, 2],
        [3, 0, 1],
        [2, 1, 7],
        [3, 1, 2],
        [0, 1, 2],
        [2, 0, 1],
        [4, 0, 1],
    ]
    obj, model = _mesh_object(vertices, faces, center=[0.0, 0.0, 1.0]), jg.ContactModel(7)
    grasp = [7, 6, 5, 11, 8, 4, 0]
    assert ref_force_closure_lp(lp_wrenches(obj, model, grasp))
    opt = jg.optimize(obj, model, [grasp], max_iter=5)
    changed = not np.array_equal(opt.grasps[0], grasp)
    assert opt.iterations[0] == 0 or changed, (
        f"{opt.iterations[0]} swaps, yet the grasp is unchanged: {opt.history[0]}"
    )
    q0, q1 = float(opt.initial_quality[0]), float(opt.quality[0])
    assert q1 >= q0 > 0, f"initial {q0!r}, final {q1!r} after {opt.iterations[0]} swaps"
