"""Do the grasps hold? Fingertips on a grasp's contacts in MuJoCo, a squeeze, then pushes.

The protocol follows DexGraspBench's (MuJoCo), adapted to point fingertips; nothing of
jaxgrasp's quality or force-closure test enters it:

- The object is one free body of `mass` kg (inertia from the mesh, its convex hull when the mesh
  is not watertight), collided as convex pieces (decompose.py); gravity is off.
- Each finger is a sphere of radius `tip_radius` x the object's bounding-box diagonal on three
  world-axis slide joints, driven by position actuators with a force limit: the model is the
  same for every grasp and only the targets change. Fingertips do not collide with each other.
  Contacts have condim 3 and friction `mu_sim` (elliptic cones), or condim 1 without friction.
- Stages, each a straight move of the targets: the tips start at p - (r + d) n (pre-grasp, d =
  APPROACH_M, n the inward normal), approach to p - r n, then squeeze to a target SQUEEZE_DEPTH
  inside, so that each finger presses with about squeeze_force N, and hold.
- From the squeezed state, twelve disturbances of DISTURBANCE_S each: a force of 10 x mass N on
  the centre of mass along +-x, +-y, +-z, then torques of that force times half the object's
  radius about the same axes. A grasp holds one when the object's centre of mass moves less than
  10 % of the bounding-box diagonal and it turns less than 15 degrees (also reported:
  DexGraspBench's absolute rule, 5 cm and 15 degrees).

Many grasps run at once with `mujoco.rollout` on one thread per core: the approach and squeeze
of every grasp in one batch, then the twelve disturbances of every grasp from its squeezed state.
"""

from __future__ import annotations

import dataclasses
import typing
import warnings

import numpy as np

# (SciPy: imported in the functions that use it, as importing it takes 0.3-0.5 s of a command.)
from jaxgrasp._src import progress as waiting
from jaxgrasp._src.batching import WORKERS
from jaxgrasp._src.contact import ContactModel
from jaxgrasp._src.decompose import convex_pieces
from jaxgrasp._src.errors import InputError

TIMESTEP_S = 0.004  # DexGraspBench's eval.yaml
APPROACH_M = 0.01  # pre-grasp distance from the surface
STAGE_S = (0.25, 0.25, 0.2)  # approach, squeeze, hold
DISTURBANCE_S = 2.0
TIP_MASS_KG = 0.05
TIP_STIFFNESS = 2000.0  # N/m of the position actuators; critically damped
SQUEEZE_FORCE_N = 5.0
FORCE_LIMIT_N = 20.0  # per actuator (one axis of one finger)
RELATIVE_SHIFT = 0.1  # of the bounding-box diagonal
ABSOLUTE_SHIFT_M = 0.05
TURN_DEG = 15.0
# MuJoCo's soft contacts let a finger creep along the surface under a steady push; friction
# cones weighted ten times their normals (impratio, as MuJoCo's documentation advises for
# grasping with elliptic cones) and a few no-slip iterations keep a sticking contact stuck.
IMPRATIO = 10
# Stiffer contacts than MuJoCo's default (time constant 0.02 s): at the default a finger sank a
# millimetre into the object and pressed with half its stated force.
SOLREF = "0.008 1"
SOLIMP = "0.95 0.99 0.0005"
NOSLIP_ITERATIONS = 5
CHUNK = 64  # grasps per rollout batch (its states are kept for one batch only)


class UnitsWarning(UserWarning):
    """The object's units were guessed from its size."""


@dataclasses.dataclass(frozen=True, eq=False)
class SimulationResult:
    """What MuJoCo made of R grasps under D disturbances.

    Attributes:
      success: (R,) held under every disturbance (the relative rule).
      held: (R, D) per disturbance, relative rule; held_absolute: (R, D) DexGraspBench's 5 cm.
      disturbances: (D, 6) the world force (N) and torque (N m) of each.
      shift: (R, D) the centre of mass's largest displacement (object units); turn: (R, D) its
        largest rotation (degrees), from the squeezed state.
      contact_error: (R, n) distance (object units) from each intended contact to where its
        fingertip touched after the squeeze; NaN where it touched nothing.
      settings: the protocol's values (units, scale, radii, forces, times, mu_sim).
    """

    success: np.ndarray
    held: np.ndarray
    held_absolute: np.ndarray
    disturbances: np.ndarray
    shift: np.ndarray
    turn: np.ndarray
    contact_error: np.ndarray
    settings: dict

    def block(self, r: int) -> dict:
        """Grasp r as the result file's "simulation" entry (plain JSON types)."""
        return {
            "success": bool(self.success[r]),
            "held": self.held[r].tolist(),
            "held_absolute": self.held_absolute[r].tolist(),
            "shift": self.shift[r].tolist(),
            "turn": self.turn[r].tolist(),
            "contact_error": [None if np.isnan(x) else float(x) for x in self.contact_error[r]],
        }

    def summary(self) -> str:
        s = self.settings
        return (
            f"simulation (MuJoCo, mu_sim={s['mu_sim']:g}, {s['units']}): "
            f"{int(self.success.sum())}/{len(self.success)} grasps held every disturbance; "
            f"per disturbance {np.mean(self.held):.0%} (absolute rule "
            f"{np.mean(self.held_absolute):.0%}); median contact error "
            f"{np.nanmedian(self.contact_error):.3g} object units"
        )


def simulate(
    obj,
    model: ContactModel,
    grasps,
    *,
    mu_sim: float | None = None,
    units: str | None = None,
    mass: float = 0.1,
    tip_radius: float = 0.02,
    squeeze_force: float = SQUEEZE_FORCE_N,
    progress: bool = False,
) -> SimulationResult:
    """Simulates each grasp in MuJoCo: fingertips on its contacts, a squeeze, twelve pushes.

    Args:
      obj: a GraspObject loaded from a mesh (a point cloud has nothing to collide).
      model: the ContactModel; its mu is the default mu_sim, and mu 0 means condim 1.
      grasps: (R, k) or (k,) point indices, any number k >= 1 of fingers (this is physics: it
        does not ask whether the grasp is force closure).
      mu_sim: the simulator's friction coefficient (default model.mu).
      units: "m" or "mm"; default the mesh's own metadata, else millimetres when the bounding-box
        diagonal exceeds 2 (with a UnitsWarning), else metres.
      mass: the object's mass (kg); tip_radius: the fingertips' radius over the object's
        bounding-box diagonal; squeeze_force: each finger's press (N).
      progress: show a bar of grasps done on stderr while it runs.
    Returns:
      SimulationResult (see the module docstring for the protocol).
    """
    mujoco = _mujoco()
    mu = float(model.mu if mu_sim is None else mu_sim)
    if not np.isfinite(mu) or mu < 0:
        raise InputError(f"mu_sim must be a finite number >= 0, got {mu_sim!r}")
    if obj.mesh is None:
        raise InputError(
            f"{obj.source} is a point cloud: simulation needs a mesh to collide (load the mesh)"
        )
    g = _grasps(obj, grasps)
    scene = scene_of(obj, g, mu, units, mass, tip_radius, squeeze_force)
    scale, diag_m = scene.scale, scene.diag_m
    mj = mujoco.MjModel.from_xml_string(scene.xml)
    out = []
    with waiting.bar("Simulation", len(g), progress, unit="grasp"):
        for s in range(0, len(g), CHUNK):
            part = slice(s, s + CHUNK)
            out.append(
                _run_chunk(
                    mujoco,
                    mj,
                    scene.pre[part],
                    scene.surface[part],
                    scene.squeezed[part],
                    scene.points[part],
                    scene.com,
                    scene.disturbances,
                )
            )
            waiting.report(len(g[part]))
    shift, turn, error = (np.concatenate(x) for x in zip(*out))
    held = (shift < RELATIVE_SHIFT * diag_m) & (turn < TURN_DEG)
    held_absolute = (shift < ABSOLUTE_SHIFT_M) & (turn < TURN_DEG)
    settings = {
        "engine": f"MuJoCo {mujoco.__version__}",
        "units": scene.unit,
        "scale_to_m": scale,
        "mu_sim": mu,
        "condim": 3 if mu > 0 else 1,
        "cone": "elliptic",
        "integrator": "implicitfast",
        "timestep_s": TIMESTEP_S,
        "mass_kg": mass,
        "tip_radius_m": scene.radius,
        "squeeze_force_n": squeeze_force,
        "stages_s": list(STAGE_S),
        "disturbance_s": DISTURBANCE_S,
        "rule": f"shift < {RELATIVE_SHIFT:g} x diagonal and turn < {TURN_DEG:g} deg",
    }
    return SimulationResult(
        held.all(axis=1),
        held,
        held_absolute,
        scene.disturbances,
        shift / scale,
        turn,
        error / scale,
        settings,
    )


class Scene(typing.NamedTuple):
    """What simulate() builds before it steps: the MJCF model, and each grasp's tip targets
    (R, k, 3) in metres: pre-grasp, on the surface, squeezed; also used by
    scripts/mjx_vs_rollout.py, so that another engine runs the very same protocol."""

    xml: str
    com: np.ndarray
    scale: float
    unit: str
    diag_m: float
    radius: float
    pieces: list
    points: np.ndarray
    pre: np.ndarray
    surface: np.ndarray
    squeezed: np.ndarray
    disturbances: np.ndarray


def scene_of(obj, g, mu, units, mass, tip_radius, squeeze_force) -> Scene:
    """The Scene of validated (R, k) grasps g (see simulate for the arguments)."""
    diagonal = float(np.linalg.norm(np.ptp(obj.mesh.vertices, axis=0)))  # object units
    scale, unit = _scale(obj, units, diagonal)
    diag_m = diagonal * scale
    radius = tip_radius * diag_m
    pieces = [p * scale for p in convex_pieces(obj.mesh)]
    xml, com = _model_xml(obj, pieces, g.shape[1], mu, scale, radius, mass)
    points, normals = obj.points[g] * scale, obj.normals[g]  # (R, k, 3)
    surface = points - radius * normals
    pre = surface - _clearance(pieces, surface, normals, radius)[..., None] * normals
    squeezed = surface + squeeze_force / TIP_STIFFNESS * normals
    disturbances = _disturbances(mass, diag_m)
    return Scene(
        xml, com, scale, unit, diag_m, radius, pieces, points, pre, surface, squeezed, disturbances
    )


def _mujoco():
    try:
        import mujoco
        import mujoco.rollout  # noqa: F401
    except ImportError:
        raise InputError(
            'simulation needs the sim extra (MuJoCo, CoACD): pip install -e ".[sim]"'
        ) from None
    return mujoco


def _grasps(obj, grasps):
    try:
        g = np.asarray(grasps)
    except (TypeError, ValueError):
        raise InputError("grasps must be an array of point indices") from None
    if g.ndim == 1:
        g = g[None]
    if g.ndim != 2 or g.shape[1] == 0 or g.shape[0] == 0 or not np.issubdtype(g.dtype, np.integer):
        raise InputError(f"grasps must be (R, fingers) integer point indices, got {g.shape}")
    if np.any((g < 0) | (g >= obj.n_points)):
        raise InputError(f"a contact index is out of range: the object has {obj.n_points} points")
    return g.astype(np.int64)


def _scale(obj, units, diagonal):
    """(metres per object unit, a word for it); diagonal: the mesh's bounding-box diagonal."""
    if units is None:
        units = getattr(obj.mesh, "units", None)
        if units not in ("m", "mm", "meters", "millimeters"):
            units = None
    if units is None:
        units = "mm" if diagonal > 2 else "m"
        warnings.warn(
            f"{obj.source} does not say its units: its bounding-box diagonal is {diagonal:.4g}, "
            f"so it is taken to be in {'millimetres' if units == 'mm' else 'metres'}; pass "
            f"units= (the command's --units)",
            UnitsWarning,
            stacklevel=3,
        )
    units = {"meters": "m", "millimeters": "mm"}.get(units, units)
    if units not in ("m", "mm"):
        raise InputError(f"units must be m or mm, got {units!r}")
    return (1.0 if units == "m" else 1e-3), units


def _inertia(mesh, scale, mass):
    """(centre of mass (3,), full inertia (6,)) in metres, of the mesh or its convex hull."""
    solid = mesh if mesh.is_watertight and mesh.volume > 0 else mesh.convex_hull
    solid = solid.copy()
    solid.apply_scale(scale)
    i = solid.moment_inertia * (mass / solid.volume)  # about the centre of mass
    return solid.center_mass, [i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]]


def _clearance(pieces, surface, normals, radius):
    """(R, k) approach distances: APPROACH_M, halved (to 0 at the last) until the tip's sphere at
    the pre-grasp point lies clear of every convex piece (outside one of its face planes by the
    radius), so that no finger starts inside the object where it is concave."""
    from scipy.spatial import ConvexHull

    planes = [ConvexHull(p).equations for p in pieces]
    distance = np.full(surface.shape[:2], APPROACH_M)
    for _ in range(6):
        centre = surface - distance[..., None] * normals
        inside = np.zeros(distance.shape, bool)
        for eq in planes:
            inside |= np.max(centre @ eq[:, :3].T + eq[:, 3], axis=-1) < radius
        if not inside.any():
            break
        distance = np.where(inside, distance / 2, distance)
    return distance


def _model_xml(obj, pieces, fingers, mu, scale, radius, mass):
    """The MJCF model (pieces in metres) and the object's centre of mass (metres)."""
    com, inertia = _inertia(obj.mesh, scale, mass)
    condim = 3 if mu > 0 else 1
    friction = f"{max(mu, 0.0):.9g} 0 0"
    contact = f'condim="{condim}" friction="{friction}" solref="{SOLREF}" solimp="{SOLIMP}"'
    assets = "\n".join(
        f'<mesh name="piece{i}" vertex="{" ".join(f"{x:.9g}" for x in p.ravel())}"/>'
        for i, p in enumerate(pieces)
    )
    geoms = "\n".join(
        f'<geom type="mesh" mesh="piece{i}" contype="1" conaffinity="2" {contact}/>'
        for i in range(len(pieces))
    )
    damping = 2 * np.sqrt(TIP_STIFFNESS * TIP_MASS_KG)
    tips, actuators = [], []
    for k in range(fingers):
        joints = "".join(
            f'<joint name="t{k}{a}" type="slide" axis="{axis}"/>'
            for a, axis in zip("xyz", ("1 0 0", "0 1 0", "0 0 1"))
        )
        tips.append(
            f'<body name="tip{k}">{joints}<geom type="sphere" size="{radius:.9g}" '
            f'mass="{TIP_MASS_KG}" contype="2" conaffinity="1" {contact}/></body>'
        )
        actuators += [
            f'<position joint="t{k}{a}" kp="{TIP_STIFFNESS}" kv="{damping:.9g}" '
            f'forcerange="{-FORCE_LIMIT_N} {FORCE_LIMIT_N}" forcelimited="true"/>'
            for a in "xyz"
        ]
    xml = f"""<mujoco model="jaxgrasp">
<option timestep="{TIMESTEP_S}" integrator="implicitfast" cone="elliptic" impratio="{IMPRATIO}"
 noslip_iterations="{NOSLIP_ITERATIONS}" gravity="0 0 0"/>
<asset>{assets}</asset>
<worldbody>
<body name="object"><freejoint/>
<inertial pos="{" ".join(f"{x:.9g}" for x in com)}" mass="{mass}"
 fullinertia="{" ".join(f"{x:.9g}" for x in inertia)}"/>
{geoms}
</body>
{"".join(tips)}
</worldbody>
<actuator>{"".join(actuators)}</actuator>
</mujoco>"""
    return xml, np.asarray(com)


def _disturbances(mass, diagonal):
    """(12, 6): forces of 10 m N along +-x, +-y, +-z, then torques of that force x half the
    object's radius (a quarter of its diagonal) about the same axes."""
    force = 10.0 * mass
    axes = np.vstack([np.eye(3), -np.eye(3)])
    zero = np.zeros((6, 3))
    return np.vstack(
        [np.hstack([force * axes, zero]), np.hstack([zero, force * diagonal / 4 * axes])]
    )


def _run_chunk(mujoco, mj, pre, surface, squeezed, points, com, disturbances):
    """(shift (B, D) m, turn (B, D) deg, contact error (B, k) m) of B grasps."""
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    datas = [mujoco.MjData(mj) for _ in range(WORKERS)]
    data = datas[0]
    batch, fingers = pre.shape[:2]
    states = []
    for b in range(batch):  # each grasp's start: the object at rest, the tips at pre-grasp
        mujoco.mj_resetData(mj, data)
        data.qpos[7:] = pre[b].ravel()
        state = np.empty(mujoco.mj_stateSize(mj, full))
        mujoco.mj_getState(mj, data, state, full)
        states.append(state)
    steps = [int(round(t / TIMESTEP_S)) for t in STAGE_S]
    ramps = [np.linspace(0, 1, s, endpoint=False)[None, :, None] + 1 / s for s in steps]
    a, z = pre.reshape(batch, 1, -1), surface.reshape(batch, 1, -1)
    q = squeezed.reshape(batch, 1, -1)
    control = np.concatenate(
        [a + ramps[0] * (z - a), z + ramps[1] * (q - z), np.repeat(q, steps[2], axis=1)], axis=1
    )
    trajectory, _ = mujoco.rollout.rollout(mj, datas, np.array(states), control)
    start = trajectory[:, -1]  # the squeezed state of each grasp
    error = _contact_errors(mujoco, mj, data, start, points, full)
    n_steps, n_dist = int(round(DISTURBANCE_S / TIMESTEP_S)), len(disturbances)
    spec = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED
    xfrc = np.zeros((n_dist, mj.nbody, 6))
    xfrc[:, 1] = disturbances  # body 1 is the object (0 is the world)
    controls = np.concatenate(
        [np.repeat(q[:, 0], n_dist, axis=0), np.tile(xfrc.reshape(n_dist, -1), (batch, 1))],
        axis=1,
    )[:, None, :]
    pushed, _ = mujoco.rollout.rollout(
        mj, datas, np.repeat(start, n_dist, axis=0), controls, control_spec=spec, nstep=n_steps
    )
    qpos = slice(1, 1 + mj.nq)  # full-physics state: time, qpos, qvel, ...
    pose0 = start[:, qpos][:, :7]
    poses = pushed[:, :, qpos][:, :, :7].reshape(batch, n_dist, n_steps, 7)
    shift = np.linalg.norm(
        _world_com(poses, com) - _world_com(pose0[:, None, None], com), axis=-1
    ).max(axis=-1)
    turn = _angle(pose0[:, None, None, 3:], poses[..., 3:]).max(axis=-1)
    return shift, turn, error


def _world_com(pose, com):
    """The centre of mass in the world for poses (..., 7): position, quaternion (w, x, y, z)."""
    w, v = pose[..., 3:4], pose[..., 4:7]
    c = np.broadcast_to(com, v.shape)
    t = 2 * np.cross(v, c)
    return pose[..., :3] + c + w * t + np.cross(v, t)


def _angle(q0, q1):
    """Degrees between unit quaternions."""
    dot = np.abs(np.sum(q0 * q1, axis=-1))
    return np.degrees(2 * np.arccos(np.clip(dot, 0.0, 1.0)))


def _contact_errors(mujoco, mj, data, states, points, full):
    """(B, k) distance from each intended contact to the fingertip's contact with the object."""
    error = np.full(points.shape[:2], np.nan)
    tip_geom = {mj.body_geomadr[mj.body(f"tip{k}").id]: k for k in range(points.shape[1])}
    for b, state in enumerate(states):
        mujoco.mj_setState(mj, data, state, full)
        mujoco.mj_forward(mj, data)
        position, rotation = data.xpos[1], data.xmat[1].reshape(3, 3)  # the object's pose
        for c in data.contact[: data.ncon]:
            for geom in (c.geom1, c.geom2):
                k = tip_geom.get(geom)
                if k is not None:  # where it touched, in the object's frame
                    distance = np.linalg.norm(rotation.T @ (c.pos - position) - points[b, k])
                    if not distance >= error[b, k]:  # the nearest contact of the tip
                        error[b, k] = distance
    return error
