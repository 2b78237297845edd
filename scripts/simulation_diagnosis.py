"""Why do some of Algorithm 2's finals not hold in MuJoCo? Three measurements per grasp set.

    python scripts/simulation_diagnosis.py [--restarts 16] [--quick]

For the knight and the box, 4 fingers mu 0.5 (m 8) and 7 frictionless fingers: Algorithm 2's
finals (seed 0, strategy first), Algorithm 1's initial grasps and random grasps. Printed:
- crease: the largest angle between a contact's triangle and a neighbour (trimesh's face
  adjacency), and the contact triangles' median area over the mesh's;
- collision normal: each fingertip placed at its contact (centre p - r n, tangent to the mesh),
  the object fixed: the angle between MuJoCo's contact normal with the convex pieces and the
  mesh's normal at p, which is the only direction a frictionless finger can push along;
- protocol: the success rate of jg.simulate (the object free while the fingers close), of the
  same protocol with the object held still until the squeeze is done (then released for the
  hold stage and the twelve pushes), and, without friction, of that with each finger's press
  weighted so that the mesh's normal forces balance (an LP, the smallest weight as large as it
  can be).
Random grasps get the first two only (the last is for grasps that could hold).
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np
from scipy.optimize import linprog

import jaxgrasp as jg
from jaxgrasp._src import simulate as protocol

MODELS = (jg.ContactModel(4, mu=0.5, cone_edges=8), jg.ContactModel(7))
FLAT_DEG = 5.0  # the crease-free Ω of the frictionless rows: no angle to a neighbour above it


def crease_angles(mesh):
    """(F,) degrees: each triangle's largest angle to a neighbour."""
    sharp = np.zeros(len(mesh.faces))
    angles = np.degrees(mesh.face_adjacency_angles)
    for side in (0, 1):
        np.maximum.at(sharp, mesh.face_adjacency[:, side], angles)
    return sharp


def collision_normal_angles(mujoco, obj, scene, grasps):
    """(R, k) degrees between MuJoCo's contact normal at each tip, placed at its contact with
    the object fixed, and the mesh's normal there (NaN: no piece within a tip radius). The
    nearest piece counts."""
    near = f'contype="1" conaffinity="2" margin="{scene.radius:.9g}"'
    mj = mujoco.MjModel.from_xml_string(scene.xml.replace('contype="1" conaffinity="2"', near))
    data = mujoco.MjData(mj)
    tips = {mj.body_geomadr[mj.body(f"tip{k}").id]: k for k in range(grasps.shape[1])}
    out = np.full(grasps.shape, np.nan)
    for r, g in enumerate(grasps):
        data.qpos[:7] = [0, 0, 0, 1, 0, 0, 0]
        data.qpos[7:] = scene.surface[r].ravel()
        mujoco.mj_forward(mj, data)
        deepest = {}
        for c in data.contact[: data.ncon]:
            k = tips.get(c.geom1, tips.get(c.geom2))
            if k is not None and (k not in deepest or c.dist < deepest[k][0]):
                deepest[k] = (c.dist, c.frame[:3].copy())
        for k, (_, normal) in deepest.items():
            out[r, k] = np.degrees(np.arccos(min(1.0, abs(normal @ obj.normals[g[k]]))))
    return out


def balanced_presses(obj, grasp):
    """(k,) weights, mean 1, that put the mesh's normal forces at the contacts in equilibrium
    (forces and torques about the centre), the smallest as large as it can be; None if none."""
    k = len(grasp)
    n = obj.normals[grasp]
    wrenches = np.hstack([n, np.cross(obj.points[grasp] - obj.center, n)])
    cost = np.zeros(k + 1)
    cost[-1] = -1.0  # maximise t, the smallest weight
    a_eq = np.zeros((7, k + 1))
    a_eq[:6, :k], a_eq[6, :k] = wrenches.T, 1.0
    b_eq = np.zeros(7)
    b_eq[6] = k
    a_ub = np.hstack([-np.eye(k), np.ones((k, 1))])
    res = linprog(
        cost,
        A_ub=a_ub,
        b_ub=np.zeros(k),
        A_eq=a_eq,
        b_eq=b_eq,
        bounds=[(0, None)] * k + [(None, None)],
    )
    return res.x[:k] if res.status == 0 and res.x[-1] > 0 else None


def held_while_closing(mujoco, obj, scene, grasps, balanced):
    """Success (R,) bool under simulate's approach, squeeze, hold and pushes, with the object
    held still (its pose and velocity reset after every step) until the squeeze is done; and
    drift (R,) the object's displacement (object units) 0.1 s into the hold, untouched."""
    mj = mujoco.MjModel.from_xml_string(scene.xml)
    data = mujoco.MjData(mj)
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    steps = [int(round(t / protocol.TIMESTEP_S)) for t in protocol.STAGE_S]
    pushes = int(round(protocol.DISTURBANCE_S / protocol.TIMESTEP_S))
    success, drift = np.zeros(len(grasps), bool), np.full(len(grasps), np.nan)
    drift_step = int(round(0.1 / protocol.TIMESTEP_S))
    for r, g in enumerate(grasps):
        pre, surface, squeezed = scene.pre[r], scene.surface[r], scene.squeezed[r]
        if balanced:
            weights = balanced_presses(obj, g)
            if weights is None:
                continue
            depth = weights * protocol.SQUEEZE_FORCE_N / protocol.TIP_STIFFNESS
            squeezed = surface + depth[:, None] * obj.normals[g]
        mujoco.mj_resetData(mj, data)
        data.qpos[7:] = pre.ravel()
        rest = data.qpos[:7].copy()
        stages = [(pre, surface, steps[0], True), (surface, squeezed, steps[1], True)]
        stages.append((squeezed, squeezed, steps[2], False))
        for start, end, count, hold in stages:
            for s in range(count):
                data.ctrl[:] = (start + (s + 1) / count * (end - start)).ravel()
                mujoco.mj_step(mj, data)
                if hold:
                    data.qpos[:7], data.qvel[:6] = rest, 0.0
                elif s + 1 == drift_step:
                    drift[r] = np.linalg.norm(data.qpos[:3] - rest[:3]) / scene.scale
        state = np.empty(mujoco.mj_stateSize(mj, full))
        mujoco.mj_getState(mj, data, state, full)
        pose0, held = data.qpos[:7].copy(), True
        for push in scene.disturbances:
            mujoco.mj_setState(mj, data, state, full)
            data.xfrc_applied[1] = push
            poses = []
            for _ in range(pushes):
                mujoco.mj_step(mj, data)
                poses.append(data.qpos[:7].copy())
            poses = np.array(poses)
            com0 = protocol._world_com(pose0, scene.com)
            shift = np.linalg.norm(protocol._world_com(poses, scene.com) - com0, axis=-1).max()
            turn = protocol._angle(pose0[3:], poses[:, 3:]).max()
            held &= shift < protocol.RELATIVE_SHIFT * scene.diag_m and turn < protocol.TURN_DEG
        success[r] = held
    return success, drift


def row(mujoco, obj, model, name, label, grasps, sharp, area):
    """The table's cells for one set of grasps."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", jg.UnitsWarning)
        scene = protocol.scene_of(obj, grasps, model.mu, "mm", 0.1, 0.02, protocol.SQUEEZE_FORCE_N)
    normal = collision_normal_angles(mujoco, obj, scene, grasps)
    cells = [
        name,
        f"4 fingers, μ {model.mu:g}" if model.mu else "7 frictionless",
        label,
        len(grasps),
        f"{np.median(sharp[grasps]):.0f}°, {np.mean(sharp[grasps] > 30):.0%}",
        f"{np.median(area[grasps]) / np.median(area):.2f}",
        f"{np.nanmedian(normal):.1f}°, {np.nanmean(normal > 20):.0%}",
    ]
    if label == "random":
        return cells + ["", "", "", ""]
    free = jg.simulate(obj, model, grasps, units="mm").success
    held, drift = held_while_closing(mujoco, obj, scene, grasps, balanced=False)
    cells += [f"{free.mean():.0%}", f"{held.mean():.0%}"]
    if model.mu:  # friction balances what the normal presses do not
        cells.append("")
    else:
        held, drift = held_while_closing(mujoco, obj, scene, grasps, balanced=True)
        cells.append(f"{held.mean():.0%}")
    return cells + [f"{np.nanmedian(drift):.3g}"]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--restarts", type=int, default=16)
    parser.add_argument("--quick", action="store_true", help="the box only, 2 restarts (CI)")
    args = parser.parse_args()
    import mujoco

    restarts = 2 if args.quick else args.restarts
    rng = np.random.default_rng(0)
    header = [
        "object",
        "model",
        "grasps",
        "count",
        "crease angle (median, share > 30°)",
        "triangle area / median",
        "collision normal off the mesh's (median, share > 20°)",
        "success: free",
        "held while closing",
        "held, presses balanced",
        "drift 0.1 s after release (median)",
    ]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for name in ["box"] if args.quick else ["knight", "box"]:
        obj = jg.load_object(name)
        sharp, area = crease_angles(obj.mesh), obj.mesh.area_faces
        for model in MODELS:
            res = jg.synthesize(obj, model, restarts=restarts, seed=0, strategy="first")
            sets = {
                "Algorithm 2 (final)": res.opt.grasps[res.fc.found],
                "Algorithm 1 (initial)": res.initial[res.fc.found],
                "random": np.array(
                    [
                        rng.choice(obj.n_points, model.fingers, replace=False)
                        for _ in range(restarts)
                    ]
                ),
            }
            if not model.mu:  # Ω without the crease triangles: normals the simulator can meet
                keep = np.flatnonzero(sharp <= FLAT_DEG)
                flat = jg.GraspObject(
                    obj.points[keep],
                    obj.normals[keep],
                    obj.center,
                    obj.torque_scale,
                    obj.source,
                    obj.center_kind,
                    mesh=obj.mesh,
                    normals_kind=obj.normals_kind,
                )
                opt = jg.synthesize(flat, model, restarts=restarts, seed=0, strategy="first")
                label = f"Algorithm 2 (final), Ω: creases ≤ {FLAT_DEG:g}° ({len(keep)} points)"
                sets[label] = keep[opt.opt.grasps[opt.fc.found]]
            for label, grasps in sets.items():
                print(
                    "| "
                    + " | ".join(
                        map(str, row(mujoco, obj, model, name, label, grasps, sharp, area))
                    )
                    + " |",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
