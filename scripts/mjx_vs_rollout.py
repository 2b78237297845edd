"""MuJoCo MJX (JAX, jax.vmap) against mujoco.rollout (C MuJoCo, threads) on jg.simulate's model.

Issue 11 asks which engine runs many grasps at once; this script is the measurement behind the
choice of mujoco.rollout (README, "Do the grasps hold?"). Two steps, in two environments, because
mujoco-mjx must match its mujoco version and the registry's newest mujoco-mjx (4.1) needs a
mujoco the registry does not have for the version jaxgrasp's [sim] extra installs:

    python scripts/mjx_vs_rollout.py --dump                  # this project's venv: model, inputs
    python -m venv /tmp/mjxenv && /tmp/mjxenv/bin/pip install mujoco==3.17.0 mujoco-mjx==3.17.0
    /tmp/mjxenv/bin/python scripts/mjx_vs_rollout.py [--grasps K] [--steps-scale F]

--dump writes the MJCF model of jg.simulate (the knight, 4 fingers mu 0.5, 16 convex pieces) and
the tip targets of 32 final grasps (synthesize, seed 0, "first") to --dir.

Protocol (jg.simulate's, the same on every engine), per grasp: reset, tips at `pre`; stage 1
ramps ctrl pre -> surface, stage 2 surface -> squeezed, stage 3 holds squeezed; then from the
squeezed state 12 disturbance runs (ctrl = squeezed, xfrc_applied[object] = d) of disturbance_s.

Engines:
  rollout          C MuJoCo via mujoco.rollout.rollout, one MjData per thread; the model as is.
  rollout-noslip0  the same with opt.noslip_iterations = 0 (MJX has no no-slip solver, and
                   ignores the option without a word), i.e. the C reference for exactly the
                   physics MJX runs (up to float precision).
  mjx              mjx.put_model (impl=jax), jit(shard_map over CPU devices(vmap(lax.scan(
                   mjx.step)))) for approach + disturbances in one compiled function.

Usage: python mjx_vs_rollout.py [--dump] [--dir DIR] [--grasps K] [--steps-scale F]
       [--engines a,b,c] [--x64] [--mjx-devices N] [--repeats R]
"""

import argparse
import os
import sys
import tempfile
import time

p = argparse.ArgumentParser()
p.add_argument("--grasps", type=int, default=32)
p.add_argument("--steps-scale", type=float, default=1.0)
p.add_argument("--engines", default="rollout,rollout-noslip0,mjx")
p.add_argument("--threads", type=int, default=os.cpu_count() or 2, help="rollout threads")
p.add_argument(
    "--mjx-devices",
    type=int,
    default=os.cpu_count() or 2,
    help="XLA host devices the batch is split over (shard_map); 1 = plain vmap",
)
p.add_argument("--x64", action="store_true", help="MJX in float64 (default float32)")
p.add_argument("--repeats", type=int, default=1, help="warm repeats (best is reported)")
p.add_argument("--dir", default=os.path.join(tempfile.gettempdir(), "jaxgrasp-mjx"))
p.add_argument("--dump", action="store_true", help="write the model and inputs to --dir, exit")
p.add_argument("--out", default=None, help="npz of per-engine shifts/turns (default DIR/...)")
args = p.parse_args()
engines = [e.strip() for e in args.engines.split(",") if e.strip()]


def dump(folder):
    """jg.simulate's scene of the knight (4 fingers mu 0.5, its defaults otherwise) for the
    final grasps of 32 restarts: the model and the tip targets."""
    import inspect

    import numpy as np

    import jaxgrasp as jg
    from jaxgrasp._src import simulate as sim

    obj, model = jg.load_object("knight"), jg.ContactModel(4, mu=0.5)
    grasps = jg.synthesize(obj, model, restarts=32, seed=0, strategy="first").opt.grasps
    default = {k: p.default for k, p in inspect.signature(sim.simulate).parameters.items()}
    scene = sim.scene_of(
        obj,
        grasps,
        model.mu,
        "mm",
        default["mass"],
        default["tip_radius"],
        default["squeeze_force"],
    )
    os.makedirs(folder, exist_ok=True)
    np.savez(
        os.path.join(folder, "inputs.npz"),
        pre=scene.pre,
        surface=scene.surface,
        squeezed=scene.squeezed,
        com=scene.com,
        disturbances=scene.disturbances,
        stage_s=np.array(sim.STAGE_S),
        timestep=sim.TIMESTEP_S,
        disturbance_s=sim.DISTURBANCE_S,
    )
    with open(os.path.join(folder, "model.xml"), "w") as f:
        f.write(scene.xml)
    print(f"wrote {folder}/model.xml ({len(scene.pieces)} convex pieces) and inputs.npz")


if args.dump:
    dump(args.dir)
    sys.exit(0)

if "mjx" in engines:  # must precede importing jax
    flags = os.environ.get("XLA_FLAGS", "")
    if args.mjx_devices > 1 and "host_platform_device_count" not in flags:
        os.environ["XLA_FLAGS"] = (
            flags + f" --xla_force_host_platform_device_count={args.mjx_devices}"
        ).strip()

import mujoco  # noqa: E402
import mujoco.rollout  # noqa: E402
import numpy as np  # noqa: E402

xml = open(os.path.join(args.dir, "model.xml")).read()
inp = np.load(os.path.join(args.dir, "inputs.npz"))
K = args.grasps
pre = inp["pre"][:K].reshape(K, -1)
surface = inp["surface"][:K].reshape(K, -1)
squeezed = inp["squeezed"][:K].reshape(K, -1)
dist = np.asarray(inp["disturbances"], float)
D = len(dist)
dt = float(inp["timestep"])
if K > len(inp["pre"]):
    sys.exit(f"only {len(inp['pre'])} grasps in inputs.npz")

m = mujoco.MjModel.from_xml_string(xml)
assert abs(m.opt.timestep - dt) < 1e-12, (m.opt.timestep, dt)
OBJ = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")
assert m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE and m.body_jntadr[OBJ] == 0
assert m.nu == pre.shape[1] and m.nq == 7 + m.nu
com = m.body_ipos[OBJ].copy()  # centre of mass in the body frame

# bounding-box diagonal of the object's mesh geoms (world frame at qpos0 = body frame)
_d = mujoco.MjData(m)
mujoco.mj_forward(m, _d)
verts = []
for g in range(m.ngeom):
    if m.geom_bodyid[g] == OBJ and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
        mid = m.geom_dataid[g]
        v = m.mesh_vert[m.mesh_vertadr[mid] : m.mesh_vertadr[mid] + m.mesh_vertnum[mid]]
        verts.append(v @ _d.geom_xmat[g].reshape(3, 3).T + _d.geom_xpos[g])
verts = np.concatenate(verts)
DIAG = float(np.linalg.norm(np.ptp(verts, axis=0)))
SHIFT_LIMIT, TURN_LIMIT = 0.1 * DIAG, 15.0

steps = [max(1, int(round(t * args.steps_scale / dt))) for t in inp["stage_s"]]
n_dist = max(1, int(round(float(inp["disturbance_s"]) * args.steps_scale / dt)))
ramps = [np.linspace(0, 1, s, endpoint=False)[None, :, None] + 1 / s for s in steps]
a, z, q = (x[:, None, :] for x in (pre, surface, squeezed))
control = np.concatenate(
    [a + ramps[0] * (z - a), z + ramps[1] * (q - z), np.repeat(q, steps[2], axis=1)], axis=1
)  # (K, T, nu)
T = control.shape[1]
qpos_init = np.tile(m.qpos0, (K, 1))
qpos_init[:, 7:] = pre


def world_com(pose):
    w, v = pose[..., 3:4], pose[..., 4:7]
    c = np.broadcast_to(com, v.shape)
    t = 2 * np.cross(v, c)
    return pose[..., :3] + c + w * t + np.cross(v, t)


def shift_turn(pose0, poses):
    """pose0 (K, 7) squeezed object pose; poses (K, D, n, 7) -> shift (K, D) m, turn (K, D) deg."""
    shift = np.linalg.norm(world_com(poses) - world_com(pose0[:, None, None]), axis=-1).max(-1)
    dot = np.abs(np.sum(pose0[:, None, None, 3:] * poses[..., 3:], axis=-1))
    turn = np.degrees(2 * np.arccos(np.clip(dot, 0, 1))).max(-1)
    return shift, turn


# ---------------------------------------------------------------- C MuJoCo (mujoco.rollout)
def run_rollout(model):
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    datas = [mujoco.MjData(model) for _ in range(args.threads)]
    data = datas[0]
    states = []
    for b in range(K):
        mujoco.mj_resetData(model, data)
        data.qpos[7:] = pre[b]
        s = np.empty(mujoco.mj_stateSize(model, full))
        mujoco.mj_getState(model, data, s, full)
        states.append(s)
    traj, _ = mujoco.rollout.rollout(model, datas, np.array(states), control)
    start = traj[:, -1]
    spec = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED
    xfrc = np.zeros((D, model.nbody, 6))
    xfrc[:, OBJ] = dist
    controls = np.concatenate(
        [np.repeat(squeezed, D, axis=0), np.tile(xfrc.reshape(D, -1), (K, 1))], axis=1
    )[:, None, :]
    pushed, _ = mujoco.rollout.rollout(
        model, datas, np.repeat(start, D, axis=0), controls, control_spec=spec, nstep=n_dist
    )
    qs = slice(1, 1 + model.nq)  # full physics state: time, qpos, qvel, act, ...
    return start[:, qs][:, :7], pushed[:, :, qs][:, :, :7].reshape(K, D, n_dist, 7)


def time_c(model):
    t0 = time.perf_counter()
    out = run_rollout(model)
    first = time.perf_counter() - t0
    warm = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        out = run_rollout(model)
        warm.append(time.perf_counter() - t0)
    return first, min(warm), out, {}


# ---------------------------------------------------------------- MJX
def time_mjx():
    import jax

    if args.x64:
        jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    from jax.sharding import PartitionSpec as P
    from mujoco import mjx

    ftype = jnp.float64 if args.x64 else jnp.float32
    extra = {}
    import warnings

    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        mx = mjx.put_model(m, impl="jax")
    msgs = sorted({str(w.message) for w in caught})
    for w in msgs[:2]:
        print("  MJX warning:", w)
    if len(msgs) > 2:
        print(f"  ... {len(msgs)} distinct MJX warnings in all (one per mesh)")
    d0 = mjx.make_data(mx)
    extra["put_model_s"] = time.perf_counter() - t0

    def approach(qpos, ctrls):
        d = d0.replace(qpos=qpos)

        def body(d, c):
            return mjx.step(mx, d.replace(ctrl=c)), None

        d, _ = jax.lax.scan(body, d, ctrls)
        return d.qpos, d.qvel, d.act, d.time

    def disturb(qpos, qvel, act, t, ctrl, f6):
        # a fresh data from the squeezed state only (like mj_setState of rollout's full state)
        d = d0.replace(
            qpos=qpos,
            qvel=qvel,
            act=act,
            time=t,
            ctrl=ctrl,
            xfrc_applied=d0.xfrc_applied.at[OBJ].set(f6),
        )

        def body(d, _):
            d = mjx.step(mx, d)
            return d, d.qpos[:7]

        _, poses = jax.lax.scan(body, d, None, length=n_dist)
        return poses

    def full(qpos, ctrls, sq, dist_):
        st = jax.vmap(approach)(qpos, ctrls)
        k = qpos.shape[0]
        rep = [jnp.repeat(x, D, axis=0) for x in st]
        poses = jax.vmap(disturb)(*rep, jnp.repeat(sq, D, axis=0), jnp.tile(dist_, (k, 1)))
        return st[0][:, :7], poses.reshape(k, D, n_dist, 7)

    ndev = len(jax.devices())
    nd = min(ndev, args.mjx_devices)
    kpad = -(-K // nd) * nd  # pad the grasp batch to a multiple of the devices
    pad = lambda x: np.concatenate([x, np.repeat(x[-1:], kpad - K, axis=0)]) if kpad > K else x
    xs = [jnp.asarray(pad(x), ftype) for x in (qpos_init, control, squeezed)]
    xs.append(jnp.asarray(dist, ftype))
    if nd > 1:
        mesh = jax.make_mesh((nd,), ("b",), devices=jax.devices()[:nd])
        from jax.sharding import NamedSharding

        xs = [
            jax.device_put(x, NamedSharding(mesh, P("b") if i < 3 else P()))
            for i, x in enumerate(xs)
        ]
        fn = jax.jit(
            jax.shard_map(
                full,
                mesh=mesh,
                in_specs=(P("b"), P("b"), P("b"), P()),
                out_specs=(P("b"), P("b")),
                check_vma=False,
            )
        )
    else:
        fn = jax.jit(full)
    extra.update(devices=nd, dtype=str(np.dtype(ftype)))

    t0 = time.perf_counter()
    compiled = fn.lower(*xs).compile()
    extra["compile_s"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    out = jax.block_until_ready(compiled(*xs))
    extra["first_exec_s"] = time.perf_counter() - t1
    first = time.perf_counter() - t0
    warm = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(*xs))
        warm.append(time.perf_counter() - t0)
    pose0, poses = (np.asarray(x, np.float64)[:K] for x in out)
    return first, min(warm), (pose0, poses), extra


# ---------------------------------------------------------------- run and report
print(
    f"mujoco {mujoco.__version__}; model: nq={m.nq} nu={m.nu} ngeom={m.ngeom} "
    f"nmesh={m.nmesh}; dt={dt} cone={mujoco.mjtCone(m.opt.cone).name} "
    f"integrator={mujoco.mjtIntegrator(m.opt.integrator).name} impratio={m.opt.impratio:g} "
    f"noslip_iterations={m.opt.noslip_iterations} iterations={m.opt.iterations} "
    f"ls_iterations={m.opt.ls_iterations}"
)
print(
    f"K={K} grasps x D={D} disturbances; steps: approach {steps} = {T}, "
    f"disturbance {n_dist} x {D}; {T + D * n_dist} steps/grasp (steps-scale "
    f"{args.steps_scale:g}); bbox diagonal {DIAG:.4g} m -> shift limit {SHIFT_LIMIT:.4g} m",
    flush=True,
)

results = {}
for e in engines:
    if e == "rollout":
        r = time_c(m)
    elif e == "rollout-noslip0":
        m0 = mujoco.MjModel.from_xml_string(xml)
        m0.opt.noslip_iterations = 0
        r = time_c(m0)
    elif e == "mjx":
        r = time_mjx()
    else:
        sys.exit(f"unknown engine {e}")
    first, warm, (pose0, poses), extra = r
    s, t = shift_turn(pose0, poses)
    results[e] = dict(first=first, warm=warm, shift=s, turn=t, pose0=pose0, extra=extra)
    print(f"  {e}: first {first:.3f} s, warm {warm:.3f} s {extra}", flush=True)

base = results[engines[0]]["warm"]
print(
    f"\n{'engine':<16}{'K':>4}{'first call s':>14}{'warm s':>10}{'grasps/s':>10}"
    f"{'ratio':>8}   (ratio = grasps/s over {engines[0]}'s)"
)
for e, r in results.items():
    print(
        f"{e:<16}{K:>4}{r['first']:>14.3f}{r['warm']:>10.3f}{K / r['warm']:>10.3f}"
        f"{base / r['warm']:>8.3f}"
    )

print(
    f"\nheld verdicts (shift < {SHIFT_LIMIT:.4g} m; and with turn < {TURN_LIMIT:g} deg), "
    f"of K x D = {K * D}:"
)
for e, r in results.items():
    h = r["shift"] < SHIFT_LIMIT
    ht = h & (r["turn"] < TURN_LIMIT)
    print(
        f"  {e:<16} held {h.sum():>4} (shift+turn {ht.sum():>4}); grasps held all D: "
        f"{h.all(1).sum()}; median shift {np.median(r['shift']):.3g} m, "
        f"max {r['shift'].max():.3g} m"
    )
names = list(results)
for i in range(len(names)):
    for j in range(i + 1, len(names)):
        ri, rj = results[names[i]], results[names[j]]
        hi, hj = ri["shift"] < SHIFT_LIMIT, rj["shift"] < SHIFT_LIMIT
        hti, htj = hi & (ri["turn"] < TURN_LIMIT), hj & (rj["turn"] < TURN_LIMIT)
        ds = np.abs(ri["shift"] - rj["shift"])
        dp = np.linalg.norm(world_com(ri["pose0"]) - world_com(rj["pose0"]), axis=-1)
        print(
            f"  {names[i]} vs {names[j]}: agree {(hi == hj).sum()}/{K * D} "
            f"(shift+turn {(hti == htj).sum()}/{K * D}); |shift diff| median "
            f"{np.median(ds):.3g} max {ds.max():.3g} m; squeezed COM diff max {dp.max():.3g} m"
        )

if K * D <= 48:
    print("\nmax COM displacement (mm) per grasp x disturbance, side by side:")
    for k in range(K):
        for e, r in results.items():
            print(f"  g{k:<3}{e:<16}" + " ".join(f"{x * 1e3:7.3f}" for x in r["shift"][k]))

out = args.out or os.path.join(args.dir, f"time_engines_K{K}_s{args.steps_scale:g}.npz")
np.savez(
    out,
    diag=DIAG,
    **{
        f"{e}_{k}": v
        for e, r in results.items()
        for k, v in r.items()
        if isinstance(v, (np.ndarray, float))
    },
)
print(f"\nsaved {out}")
