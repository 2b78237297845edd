"""Independent contact regions: how far each finger of a grasp may miss its point.

The future work of Roa & Suárez (2007), after their 2009 "primitive search zones". For a
force-closure grasp with primitive wrenches W and hull H (facets h: outward unit normal a_h,
offset e_h, quality Q = min e_h), and a target 0 < q_min < Q:

1. every hull vertex v gets a search zone S_v = {w : a_h · w >= q_min for each facet h at v};
2. a surface point qualifies for contact i when each zone of contact i's vertices holds at least
   one of the point's primitive wrenches;
3. the region R_i is the connected component of contact i's point among the qualifying points,
   in the object's neighbour graph (graph.py).

Why any pick of one point per region has quality >= q_min: for a unit direction u, the vertex v
of H that maximises u · w has u = Σ λ_h a_h over its facets, λ_h >= 0, Σ λ_h >= 1; a w' in S_v
gives u · w' >= q_min. The new hull's support is >= q_min in every direction. With task wrenches
T instead, the zones' offsets are e*_h = max_t a_h · t and the same sum shows T ⊂ the new hull.
A contact without a hull vertex has no zone: any point of its connected surface will do.

How it is computed: hulls are Qhull runs on the host, except seven frictionless contacts, whose
simplex facets come from one batched inverse. A jit kernel tests every surface point against every
zone: exactly for a simplex (six facets a zone), and otherwise against one necessary condition per
zone (the mean of its facets' inequalities) that leaves a few dozen candidates a contact, which
the host tests exactly against all of the zone's facets. Components come from scipy.sparse.csgraph
over all grasps at once, and margins from a k-d tree.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
from numpy.typing import ArrayLike

# (SciPy: imported in the functions that use it, as importing it takes 0.3-0.5 s of a command.)
from jaxgrasp._src import batching, compilation
from jaxgrasp._src import progress as waiting
from jaxgrasp._src.checks import check_grasps
from jaxgrasp._src.contact import ContactModel, frame_wrenches, object_wrenches
from jaxgrasp._src.errors import InputError
from jaxgrasp._src.graph import CLOUD_K, neighbour_graph
from jaxgrasp._src.hull import ball_radius, hull
from jaxgrasp._src.objects import GraspObject
from jaxgrasp._src.quality import simplex_facets
from jaxgrasp._src.sizes import (
    MARGIN_NEIGHBOURS,
    RESTART_CHUNK,
    SCREEN_ROWS,
    SPREAD_FACETS,
    pad_points,
)
from jaxgrasp._src.tolerances import FC_TOL, ZONE_SCREEN_SLACK

DEFAULT_RATIO = 0.5


@dataclasses.dataclass(frozen=True, eq=False)
class ContactRegions:
    """Independent contact regions of R grasps of n fingers.

    Attributes:
      regions: per grasp, a tuple of n int64 arrays of point indices, the contact first and the
        rest sorted; () for a grasp whose status is not "ok".
      quality: (R,) the grasp's quality Q (0 when not force closure).
      q_min: (R,) the quality every pick keeps (ratio * Q, or the q_min given); NaN for a task.
      sizes: (R, n) points per region (0 when the status is not "ok").
      margin: (R, n) distance (object units) from each contact to the nearest surface point
        outside its region: a finger that lands closer than this is in its region. inf when the
        region is every point; NaN when the status is not "ok".
      unconstrained: (R, n) True for a contact with no vertex on the grasp's hull: it has no
        zone, and its region is its whole connected surface.
      status: (R,) "ok", "not_fc" (the grasp is not force closure) or "no_grasp" (a row of -1).
      target: what every pick guarantees, in words.
      ratio: the ratio q_min / Q asked for, or None; task: the (K, 6) task wrenches, or None.
      connected: False when the regions are every qualifying point, not its component.
      graph: the neighbour graph the components were taken in.
    """

    regions: tuple
    quality: np.ndarray
    q_min: np.ndarray
    sizes: np.ndarray
    margin: np.ndarray
    unconstrained: np.ndarray
    status: np.ndarray
    target: str
    ratio: float | None
    task: np.ndarray | None
    connected: bool
    graph: str

    def block(self, r: int) -> dict | None:
        """Grasp r's regions as the result file's "regions" entry (plain JSON types), or None
        when its status is not "ok". An infinite margin is written null."""
        if self.status[r] != "ok":
            return None
        return {
            "ratio": self.ratio,
            "q_min": None if np.isnan(self.q_min[r]) else float(self.q_min[r]),
            "contacts": [[int(i) for i in region] for region in self.regions[r]],
            "sizes": [int(s) for s in self.sizes[r]],
            "margin": [None if np.isinf(x) else float(x) for x in self.margin[r]],
            "unconstrained": [bool(u) for u in self.unconstrained[r]],
            "connected": self.connected,
            "graph": self.graph,
        }

    def summary(self) -> str:
        """A few lines a person can read."""
        ok = self.status == "ok"
        lines = [f"contact regions ({self.target}; {self.graph}): {int(ok.sum())}/{len(ok)} grasps"]
        if ok.any():
            sizes, margin = self.sizes[ok], self.margin[ok]
            finite = margin[np.isfinite(margin)]
            lines.append(
                f"points per region: mean {sizes.mean():.3g}, median {np.median(sizes):.3g}, "
                f"max {sizes.max()}; regions larger than their contact: "
                f"{np.mean(sizes > 1):.0%}"
            )
            if finite.size:
                lines.append(
                    f"margin: median {np.median(finite):.4g}, smallest {finite.min():.4g} "
                    f"(object units)"
                )
            if self.unconstrained[ok].any():
                lines.append(
                    f"{int(self.unconstrained[ok].sum())} contacts have no hull vertex: their "
                    f"region is their whole connected surface"
                )
        return "\n".join(lines)


@compilation.x64
def contact_regions(
    obj: GraspObject,
    model: ContactModel,
    grasps: ArrayLike,
    ratio: float | None = None,
    *,
    q_min: float | None = None,
    task: ArrayLike | None = None,
    connected: bool = True,
    graph_k: int = CLOUD_K,
    progress: bool = False,
) -> ContactRegions:
    """Independent contact regions: any one point per region is a grasp of quality >= q_min.

    Args:
      obj: a GraspObject; model: a ContactModel.
      grasps: (R, fingers) or (fingers,) int point indices; rows of -1 (a restart without a
        grasp) get status "no_grasp".
      ratio: q_min = ratio * Q for each grasp, 0 < ratio < 1 (default 0.5 when neither q_min
        nor task is given).
      q_min: one target for every grasp, 0 < q_min < Q of each force-closure grasp.
      task: (K, 6) wrenches in the space of grasp_wrenches (force, torque / obj.torque_scale),
        whose hull holds the origin and lies inside each grasp's hull: every pick resists them.
      connected: the component of each contact's point (default), or every qualifying point.
      graph_k: neighbours per point of a point cloud's graph (a mesh uses its triangles).
      progress: show a bar of grasps done on stderr while it runs.
    Returns:
      ContactRegions.
    Raises:
      InputError: more than one target, a ratio outside (0, 1), q_min <= 0 or >= a grasp's Q,
        a task whose hull misses the origin or leaves a grasp's hull, bad contacts.

    Examples:
      >>> import jaxgrasp as jg
      >>> obj, model = jg.load_object("knight"), jg.ContactModel(7)
      >>> res = jg.synthesize(obj, model, restarts=2)
      >>> reg = jg.contact_regions(obj, model, res.opt.grasps, ratio=0.5)
      >>> reg.sizes.shape
      (2, 7)
    """
    kind, value = _target(ratio, q_min, task)
    g = check_grasps(obj, model, grasps, allow_missing=True).reshape(-1, model.fingers)
    table = object_wrenches(obj, model)
    live = np.flatnonzero(g[:, 0] >= 0)
    chunks = [live[s : s + RESTART_CHUNK] for s in range(0, len(live), RESTART_CHUNK)]
    padded = pad_points(table.reshape(len(table), -1).T).T.reshape(-1, table.shape[1], 6)
    frames = pad_points(frame_wrenches(obj).reshape(len(table), -1).T).T.reshape(-1, 3, 6)
    with waiting.bar("Contact regions", len(live), progress, unit="grasp"):
        parts = batching.thread_map(lambda c: _hulls(table, model, g[c]), chunks)
        hulls = [h for part in parts for h in part]
        quality = np.zeros(len(g))
        quality[live] = [h.quality for h in hulls]
        targets = [_facet_targets(h, kind, value, r) for h, r in zip(hulls, live)]
        graph, description = neighbour_graph(obj, graph_k)
        within = graph if connected else None
        qualifying = batching.thread_map(
            lambda c: _qualifying(table, padded, frames, model, c, hulls, targets, live, g, within),
            chunks,
        )
    ok = live[quality[live] > 0]
    found = {r: q for part in qualifying for r, q in part.items()}
    pairs = [(r, i) for r in ok for i in range(model.fingers)]
    seeds = np.array([g[r, i] for r, i in pairs], dtype=np.int64)
    sets = [found[r][i] for r, i in pairs]
    chosen = _components(graph, sets, seeds) if connected else sets
    margins = _margins(obj.points, chosen, seeds)

    n = model.fingers
    regions = [()] * len(g)
    sizes, margin = np.zeros((len(g), n), np.int64), np.full((len(g), n), np.nan)
    unconstrained = np.zeros((len(g), n), bool)
    for k, (r, i) in enumerate(pairs):
        regions[r] = regions[r] + (chosen[k],)
        sizes[r, i], margin[r, i] = len(chosen[k]), margins[k]
    hull_of = dict(zip(live, hulls))
    for r in ok:
        unconstrained[r] = hull_of[r].free_contacts(n)
    status = np.full(len(g), "no_grasp", dtype=object)
    status[live] = "not_fc"
    status[ok] = "ok"
    q = np.full(len(g), np.nan)
    if kind != "task":
        q[ok] = value * quality[ok] if kind == "ratio" else value
    return ContactRegions(
        tuple(regions),
        quality,
        q,
        sizes,
        margin,
        unconstrained,
        status.astype(str),
        _describe(kind, value),
        value if kind == "ratio" else None,
        value if kind == "task" else None,
        bool(connected),
        description,
    )


# ------------------------------------------------------------------------------------- targets


def _target(ratio, q_min, task):
    given = [
        name for name, v in (("ratio", ratio), ("q_min", q_min), ("task", task)) if v is not None
    ]
    if len(given) > 1:
        raise InputError(f"give one of ratio, q_min or task, not {' and '.join(given)}")
    if not given:
        return "ratio", DEFAULT_RATIO
    if ratio is not None:
        return "ratio", check_ratio(ratio)
    if q_min is not None:
        q = _number(q_min, "q_min")
        if not q > 0:
            raise InputError(f"q_min must be > 0, got {q_min!r}")
        return "q_min", q
    try:
        t = np.asarray(task, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("task must be a (K, 6) array of wrenches") from None
    if t.ndim != 2 or t.shape[1] != 6 or len(t) == 0 or not np.all(np.isfinite(t)):
        raise InputError(f"task must be a (K, 6) array of finite wrenches, got shape {t.shape}")
    if not _holds_origin(t):
        raise InputError(
            "the task wrenches' hull does not hold the origin: a grasp resisting them would have "
            "to push; include the zero wrench"
        )
    return "task", t


def check_ratio(ratio) -> float:
    """A ratio q_min / Q in (0, 1), or an InputError."""
    r = _number(ratio, "ratio")
    if not 0 < r < 1:
        raise InputError(f"ratio must be between 0 and 1 (q_min = ratio * Q), got {ratio!r}")
    return r


def _number(value, name):
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(x):
        raise InputError(f"{name} must be finite, got {value!r}")
    return x


def _holds_origin(t):
    """True when the origin is in the convex hull of the rows of t (an LP: Σλ t = 0, Σλ = 1)."""
    from scipy.optimize import linprog

    k = len(t)
    lp = linprog(
        np.zeros(k),
        A_eq=np.vstack([t.T, np.ones((1, k))]),
        b_eq=np.r_[np.zeros(6), 1.0],
        bounds=(0, None),
        method="highs",
    )
    return lp.status == 0


def _describe(kind, value):
    if kind == "ratio":
        return f"quality >= {value:g} x Q"
    if kind == "q_min":
        return f"quality >= {value:g}"
    return f"resists {len(value)} task wrenches"


def _facet_targets(h, kind, value, r):
    """(F,) e*_h: the offset each facet's inequality must reach in a zone."""
    if h.quality == 0:
        return None
    if kind == "ratio":
        return np.full(len(h.offsets), value * h.quality)
    if kind == "q_min":
        if value >= h.quality:
            raise InputError(
                f"q_min={value:g} is not below the quality of grasp {r} (Q={h.quality:.6g}): "
                f"a region needs q_min < Q"
            )
        return np.full(len(h.offsets), value)
    e = np.max(h.normals @ value.T, axis=1)
    outside = e - h.offsets
    if np.max(outside) > 1e-12:
        raise InputError(
            f"a task wrench lies outside the wrench hull of grasp {r} (by {np.max(outside):.3g}): "
            f"that grasp cannot resist it"
        )
    return e


# --------------------------------------------------------------------------------------- hulls


@dataclasses.dataclass
class _Hull:
    """One grasp's hull: facets (F, 6) and offsets (F,), and each zone's facets.

    zones: (n*m,) list, entry z (wrench z of the grasp, contact z // m) the indices of the
    facets at that vertex, or None when wrench z is not a hull vertex.
    """

    quality: float
    normals: np.ndarray
    offsets: np.ndarray
    zones: list

    def free_contacts(self, fingers):
        m = len(self.zones) // fingers
        return np.array(
            [all(z is None for z in self.zones[i * m : (i + 1) * m]) for i in range(fingers)]
        )


_NOT_FC = _Hull(0.0, np.zeros((0, 6)), np.zeros(0), [])


def _hulls(table, model, grasps):
    """_Hull of each grasp (B, n)."""
    if model.simplex:
        padded = np.resize(grasps, (RESTART_CHUNK, 7))  # one compiled shape
        planes = compilation.run(_simplex_planes, jnp.asarray(table[padded, 0]))
        normals, offsets, ok = (np.asarray(x)[: len(grasps)] for x in planes)
        out = []
        for a, e, fine in zip(normals, offsets, ok):
            quality = float(np.min(e))
            if not (fine and quality > FC_TOL):
                out.append(_NOT_FC)
                continue
            zones = [np.array([k for k in range(7) if k != j]) for j in range(7)]
            out.append(_Hull(quality, a, e, zones))
        return out
    return [_qhull(table[g].reshape(-1, 6)) for g in grasps]


@jax.jit
def _simplex_planes(vertices):
    """(B, 7, 6) simplices: outward unit facet normals (B, 7, 6), offsets (B, 7), ok (B,).

    Facet k is opposite vertex k, where the barycentric coordinate β_k = a_k · x + b_k is 0 and
    β_k >= 0 inside: its outward unit normal is -a_k / |a_k| and its offset b_k / |a_k|.
    """

    def one(v):
        a, b, ok = simplex_facets(v)
        size = jnp.linalg.norm(a, axis=1)
        return -a / size[:, None], b / size, ok & jnp.all(b > 0)

    return jax.vmap(one)(vertices)


def _qhull(wrenches):
    h = hull(wrenches)
    quality = ball_radius(h)  # 0 when there is no hull or the origin is not inside
    if quality == 0:
        return _NOT_FC
    offsets = -h.equations[:, -1]
    flat = h.simplices.ravel()
    order = np.argsort(flat, kind="stable")
    facet = np.repeat(np.arange(len(h.simplices)), h.simplices.shape[1])[order]
    starts = np.searchsorted(flat[order], np.arange(len(wrenches) + 1))
    zones = [
        facet[starts[z] : starts[z + 1]] if starts[z + 1] > starts[z] else None
        for z in range(len(wrenches))
    ]
    return _Hull(quality, np.ascontiguousarray(h.equations[:, :-1]), offsets, zones)


# ------------------------------------------------------------------------------ classification


@jax.jit
def _simplex_passes(wrenches, normals, targets):
    """Which points meet every zone of each contact of B 6-simplex grasps, exactly.

    Zone j is every facet but facet j (opposite vertex j): a point meets it when the facets whose
    inequality it fails are at most facet j.

    Args:
      wrenches: (N, 6) every point's wrench; normals (B, 7, 6) and targets (B, 7) the facets.
    Returns:
      (B, 7, N) bool.
    """

    def one(args):
        a, e = args
        unmet = (wrenches @ a.T < e).astype(jnp.int32)  # (N, 7)
        return (jnp.sum(unmet, axis=1, keepdims=True) == unmet).T  # no unmet facet but j

    return jax.lax.map(one, (normals, targets))


@functools.partial(jax.jit, static_argnums=0)
def _screen_passes(m, frames, normals, targets, mu, slack):
    """Which points may meet every zone of each contact, for B grasps at once: a necessary
    condition, one inequality a zone (normals · w >= targets within slack), by the bound on a
    point's best wrench of contact.frame_wrenches (the whole friction cone's, not the edges').

    Args:
      m: inequalities per contact: its wrenches' zones times the rows of each (static).
      frames: (N, 3, 6) each point's normal and tangent wrenches; mu: the friction coefficient.
      normals: (B, n*m, 6) and targets (B, n*m), contact-major; a wrench with no zone has zero
        normals and targets -1, always met.
    Returns:
      (B, n, N) bool.
    """
    n_points = frames.shape[0]

    def one(args):
        a, e = args
        d = jnp.einsum("pkc,zc->pkz", frames, a)  # (N, 3, n*m)
        best = (d[:, 0] + mu * jnp.sqrt(d[:, 1] ** 2 + d[:, 2] ** 2)) / jnp.sqrt(1 + mu**2)
        return jnp.all((best - e >= -slack).reshape(n_points, -1, m), axis=-1).T

    return jax.lax.map(one, (normals, targets))


def _qualifying(table, padded, frames, model, rows, hulls, targets, live, grasps, graph):
    """{grasp: [n int arrays]} the points qualifying for each contact of the grasps `rows`.

    A contact's own point always qualifies (by the rule; rounding cannot drop it). With a graph,
    only the points connected to the contact among those passing the kernel are tested exactly:
    its region lies among them."""
    index = np.searchsorted(live, rows)
    chosen = [j for j in index if hulls[j].quality > 0]
    out = {}
    if chosen:
        m = table.shape[1]
        if model.simplex:
            normals, offsets = _simplex_zones(hulls, targets, chosen)
            passes = compilation.run(
                _simplex_passes,
                jnp.asarray(padded[:, 0]),
                jnp.asarray(normals),
                jnp.asarray(offsets),
            )
        else:
            spreads = {j: _spread_facets(hulls[j]) for j in chosen}
            normals, offsets = _screen_zones(hulls, targets, chosen, spreads)
            passes = compilation.run(
                _screen_passes,
                jnp.asarray(frames),
                jnp.asarray(normals),
                jnp.asarray(offsets),
                jnp.asarray(model.mu),
                jnp.asarray(ZONE_SCREEN_SLACK),
                static=(m * SCREEN_ROWS,),
            )
        passes = np.array(passes)  # writable: each contact's own point is set below
        for b, j in enumerate(chosen):
            seeds = grasps[live[j]]
            passes[b, np.arange(len(seeds)), seeds] = True
            sets = [np.flatnonzero(p[: len(table)]) for p in passes[b]]
            if not model.simplex:
                if graph is not None:
                    sets = [np.sort(c) for c in _components(graph, sets, seeds)]
                h, e, spread = hulls[j], targets[j], spreads[j]
                sets = [_exact(table, h, e, spread, i, c, m) for i, c in enumerate(sets)]
                sets = [c if s in c else np.union1d(c, [s]) for c, s in zip(sets, seeds)]
            out[int(live[j])] = sets
    waiting.report(len(rows))
    return out


def _simplex_zones(hulls, targets, chosen):
    """The facets of 6-simplices, padded to RESTART_CHUNK grasps (the padding is never read)."""
    normals = np.zeros((RESTART_CHUNK, 7, 6))
    offsets = np.zeros((RESTART_CHUNK, 7))
    for k, j in enumerate(chosen):
        normals[k], offsets[k] = hulls[j].normals, targets[j]
    return normals, offsets


def _screen_zones(hulls, targets, chosen, spreads):
    """Necessary conditions per zone, SCREEN_ROWS inequalities each: the mean of all of the
    zone's, then the most spread out of its own."""
    n_zones = len(hulls[chosen[0]].zones)
    normals = np.zeros((RESTART_CHUNK, n_zones, SCREEN_ROWS, 6))
    offsets = np.full((RESTART_CHUNK, n_zones, SCREEN_ROWS), -1.0)
    for k, j in enumerate(chosen):
        h, e, spread = hulls[j], targets[j], spreads[j]
        for z, facets in enumerate(h.zones):
            if facets is not None:
                normals[k, z, 0] = h.normals[facets].mean(axis=0)
                offsets[k, z, 0] = e[facets].mean()
                few = spread[z, : SCREEN_ROWS - 1]
                normals[k, z, 1:], offsets[k, z, 1:] = h.normals[few], e[few]
    return normals.reshape(RESTART_CHUNK, -1, 6), offsets.reshape(RESTART_CHUNK, -1)


def _exact(table, h, e, spread, contact, candidates, m):
    """The candidates (int array) that meet every zone of `contact` exactly.

    First against a few well-spread facets of each zone (`spread`, a necessary condition that
    drops most candidates cheaply), then the survivors against all of them."""
    rows = [z for z in range(contact * m, (contact + 1) * m) if h.zones[z] is not None]
    if not rows or len(candidates) == 0:
        return candidates
    w = table[candidates].reshape(-1, 6)  # (c m, 6)
    few = spread[rows]  # (zones, S)
    d = (w @ h.normals[few.ravel()].T).reshape(len(candidates), m, *few.shape) - e[few]
    candidates = candidates[np.all(np.any(np.min(d, axis=-1) >= 0, axis=1), axis=1)]
    if len(candidates) == 0:
        return candidates
    facets = np.concatenate([h.zones[z] for z in rows])
    starts = np.cumsum([0] + [len(h.zones[z]) for z in rows[:-1]])
    d = table[candidates] @ h.normals[facets].T - e[facets]  # (c, m, Σ K)
    met = np.any(np.minimum.reduceat(d, starts, axis=-1) >= 0, axis=1)  # (c, zones)
    return candidates[np.all(met, axis=1)]


def _spread_facets(h, count=SPREAD_FACETS):
    """(n m, count) facet indices per zone, as far apart in direction as a greedy farthest-point
    order finds them (repeats where a zone has fewer); rows of -1 for wrenches with no zone."""
    valid = [z for z, f in enumerate(h.zones) if f is not None]
    width = max(len(h.zones[z]) for z in valid)
    idx = np.stack([np.resize(h.zones[z], width) for z in valid])  # (V, width), cyclic repeats
    a = h.normals[idx]  # (V, width, 6)
    every = np.arange(len(valid))
    chosen = np.zeros((len(valid), count), np.int64)
    distance = 1.0 - np.einsum("vkx,vx->vk", a, a[:, 0])
    for c in range(1, count):
        chosen[:, c] = np.argmax(distance, axis=1)
        distance = np.minimum(distance, 1.0 - np.einsum("vkx,vx->vk", a, a[every, chosen[:, c]]))
    out = np.full((len(h.zones), count), -1, np.int64)
    out[valid] = np.take_along_axis(idx, chosen, axis=1)
    return out


# ------------------------------------------------------------------------- components, margins


def _components(graph, sets, seeds):
    """The component of seeds[k] among the points sets[k] (sorted int arrays), for every k at
    once: one graph whose nodes are (k, point) pairs, joined where graph joins the points."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n_points = graph.shape[0]
    if not sets:
        return []
    counts = np.array([len(s) for s in sets])
    pair = np.repeat(np.arange(len(sets)), counts)
    point = np.concatenate(sets)
    key = pair * n_points + point  # sorted: pairs in order, points sorted within
    degree = np.diff(graph.indptr)[point]
    source = np.repeat(np.arange(len(key)), degree)
    first = np.repeat(graph.indptr[point], degree)
    step = np.arange(len(source)) - np.repeat(np.cumsum(degree) - degree, degree)
    target_key = pair[source] * n_points + graph.indices[first + step]
    at = np.minimum(np.searchsorted(key, target_key), len(key) - 1)
    joined = key[at] == target_key
    nodes = coo_matrix(
        (np.ones(int(joined.sum()), bool), (source[joined], at[joined])), shape=(len(key), len(key))
    )
    _, labels = connected_components(nodes, directed=False)
    seed_node = np.searchsorted(key, np.arange(len(sets)) * n_points + seeds)
    keep = labels == labels[seed_node][pair]
    return [
        _contact_first(p, s)
        for p, s in zip(
            np.split(point[keep], np.cumsum(np.bincount(pair[keep], minlength=len(sets)))[:-1]),
            seeds,
        )
    ]


def _contact_first(points, seed):
    return np.concatenate([[seed], points[points != seed]]).astype(np.int64)


def _margins(points, regions, seeds):
    """(P,) distance from points[seeds[k]] to the nearest point outside regions[k] (inf: none).

    The nearest MARGIN_NEIGHBOURS points of every contact come from one k-d tree query; a region
    that holds all of them is measured against every point."""
    from scipy.spatial import cKDTree

    if not regions:
        return np.zeros(0)
    n_points, count = len(points), len(regions)
    k = min(MARGIN_NEIGHBOURS, n_points)
    distance, near = cKDTree(points).query(points[seeds], k=k)
    distance, near = distance.reshape(count, k), near.reshape(count, k)
    sizes = np.array([len(r) for r in regions])
    key = np.sort(np.repeat(np.arange(count), sizes) * n_points + np.concatenate(regions))
    near_key = np.arange(count)[:, None] * n_points + near
    at = np.minimum(np.searchsorted(key, near_key), len(key) - 1)
    outside = key[at] != near_key
    out = np.where(
        outside.any(axis=1), distance[np.arange(count), np.argmax(outside, axis=1)], np.inf
    )
    for j in np.flatnonzero(~outside.any(axis=1) & (sizes < n_points)):
        mask = np.ones(n_points, bool)
        mask[regions[j]] = False
        out[j] = np.min(np.linalg.norm(points[mask] - points[seeds[j]], axis=1))
    return out
