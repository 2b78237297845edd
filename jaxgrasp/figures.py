"""Figures from result files and sweeps, after the paper's Figs. 7-12.

    plot_results("knight.json", "figs/")     # or a sweep folder: restarts.parquet and cells/*.json
    show_grasp("knight.json", restart=0, out_path="figs/knight_0.png")

matplotlib (and pyarrow, for sweeps) is imported only inside these functions. Figures are drawn
on the Agg canvas without pyplot, so a notebook's own backend and figures are left alone.
"""

from __future__ import annotations

import glob
import json
import math
import os
import re

import numpy as np

from jaxgrasp.errors import InputError
from jaxgrasp.synthesize import SCHEMA

GROUP_COLUMNS = ("object", "fingers", "mu", "cone_edges", "strategy")
QUALITY = "largest-ball quality (torques / ρ)"
DPI = 200
MAX_PANEL_GROUPS = 6      # more groups than this (and several objects): one panel per object
MAX_FACES = 12000         # meshes with more faces are decimated by vertex clustering for drawing
_MARKERS = "osD^vP<>Xph*"
_GENERIC_NAMES = {"textured", "nontextured", "model", "model_normalized", "mesh", "models",
                  "meshes", "google_16k", "google_64k", "google_512k", "poisson", "tsdf"}


def plot_results(source, out_dir) -> list[str]:
    """Writes initial_vs_final, quality_vs_iteration and improvement_factor (PNG and SVG).

    Args:
      source: a `jaxgrasp.result/1` file, or a sweep folder holding `restarts.parquet` (one row
        per restart) and `cells/*.json` (one result file per cell).
      out_dir: the folder to write into (created if missing).
    Returns:
      The six paths written.
    """
    figure = _matplotlib()
    table, histories = _load_source(os.fspath(source))
    keys = list(zip(*(table[c] for c in GROUP_COLUMNS)))
    groups = list(dict.fromkeys(keys))
    varying = [c for i, c in enumerate(GROUP_COLUMNS) if len({k[i] for k in groups}) > 1]
    split = len(groups) > MAX_PANEL_GROUPS and "object" in varying     # one panel per object
    ok = (np.asarray(table["found"], bool) & (np.asarray(table["q_initial"], float) > 0)
          & np.isfinite(np.asarray(table["q_final"], float)))
    rows = {g: [i for i in np.flatnonzero(ok) if keys[i] == g] for g in groups}
    look = {g: g[1:] if split else g for g in groups}           # alike across object panels
    looks = list(dict.fromkeys(look.values()))
    data = {g: {"q0": np.array([table["q_initial"][i] for i in rows[g]]),
                "q1": np.array([table["q_final"][i] for i in rows[g]]),
                "history": histories.get(g, []), "label": _label(g, varying),
                "short": _label(g, [c for c in varying if c != "object" or not split]),
                "panel": g[0] if split else "",
                "style": {"color": f"C{looks.index(look[g]) % 10}",
                          "marker": _MARKERS[looks.index(look[g]) % len(_MARKERS)]}}
            for g in groups if rows[g]}
    if not data:
        raise InputError(f"{source}: no restart found an FC grasp; there is nothing to plot")
    title = _label(groups[0], [c for c in GROUP_COLUMNS if c not in varying], "strategy ")
    title += f"{' · ' if title else ''}{int(ok.sum())} of {len(keys)} restarts with an FC grasp"
    os.makedirs(out_dir, exist_ok=True)
    paths = []
    for name, draw in (("initial_vs_final", _initial_vs_final),
                       ("quality_vs_iteration", _quality_vs_iteration),
                       ("improvement_factor", _improvement_factor)):
        fig = draw(figure, data, title)
        for ext in ("png", "svg"):
            paths.append(os.path.join(out_dir, f"{name}.{ext}"))
            fig.savefig(paths[-1], dpi=DPI, bbox_inches="tight")
    return paths


def show_grasp(result_path, restart, out_path, object_mesh=None) -> str:
    """Draws one restart's initial and final grasp side by side on the object.

    Contacts facing the camera are filled markers, those on the far side hollow; arrows are the
    inward normals (the fingers' push), ~10% of the object's size; frictional runs add each
    contact's cone edges. The view is the one of a grid that shows the most contacts.

    Args:
      result_path: a `jaxgrasp.result/1` file.
      restart: the run whose "restart" field equals this.
      out_path: a .png or .svg path.
      object_mesh: None to draw the file's (N, 3) points as a shaded cloud, or a
        trimesh.Trimesh or mesh path (the object's frame) to draw its triangles.
    Returns:
      out_path.
    """
    figure = _matplotlib()
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    out_path = os.fspath(out_path)
    if os.path.splitext(out_path)[1].lower() not in (".png", ".svg"):
        raise InputError(f"out_path must end in .png or .svg, got {out_path!r}")
    doc = _read_result(os.fspath(result_path))
    run = next((r for r in doc["runs"] if r.get("restart") == restart), None)
    if run is None:
        have = [r.get("restart", -1) for r in doc["runs"]]
        raise InputError(f"restart {restart} is not in {result_path} "
                         f"(it has restarts {min(have)}..{max(have)})")
    if not run.get("found"):
        raise InputError(f"restart {restart} in {result_path} found no FC grasp "
                         f"(status {run.get('status')}); there is nothing to show")
    points = np.asarray(doc["object"]["points"], float)
    perm = _vertical_first(points)                  # plot axes (x, y, up) as a rotation
    points = points[:, perm]
    length = 0.1 * float(np.ptp(points, axis=0).max())
    grasps = [run["initial"], run["final"]]
    contacts = [{k: np.asarray(g[k], float)[..., perm]                # (n, 3) and (n, m, 3)
                 for k in ("points", "normals", "edges") if k in g} for g in grasps]
    elev, azim = _best_view(-np.concatenate([c["normals"] for c in contacts]), points)
    eye, right, up = _camera(elev, azim)
    if object_mesh is not None:
        surface, outward = _mesh_triangles(object_mesh, perm)
    else:
        surface, outward = points, -np.asarray(doc["object"]["normals"], float)[:, perm]
    front = outward @ eye > 0                       # back faces of a closed surface are hidden
    lit = np.clip(outward[front] @ _unit(eye + 0.2 * up - 0.45 * right), 0, 1)   # light at left
    shade = (0.3 if object_mesh is not None else 0.15) + 0.65 * lit ** 0.7
    grey = np.column_stack([shade, shade, shade * 1.03, np.ones_like(shade)]).clip(0, 1)
    extent = np.concatenate([surface.reshape(-1, 3), points,
                             *(c["points"] - length * c["normals"] for c in contacts)])
    low, high = extent.min(0), extent.max(0)
    size, rects, centres = _layout(extent, elev, azim)

    fig = figure(size, layout=None)
    for name, grasp, c, rect, centre in zip(("initial", "final"), grasps, contacts, rects, centres):
        ax = fig.add_axes(rect, projection="3d", computed_zorder=False)
        if object_mesh is not None:
            ax.add_collection3d(Poly3DCollection(surface[front], facecolors=grey, edgecolors=grey,
                                                 linewidths=0.2, zorder=1))
        else:
            ax.scatter(*surface[front].T, c=grey, s=float(np.clip(25000 / len(points), 2, 20)),
                       marker="o", edgecolors="none", depthshade=False, zorder=1)
        _draw_contacts(ax, c, eye, length)
        ax.set(xlim=(low[0], high[0]), ylim=(low[1], high[1]), zlim=(low[2], high[2]))
        ax.set_box_aspect(high - low + 1e-9 * length)
        ax.set_proj_type("ortho")
        ax.view_init(elev=elev, azim=azim)
        ax.set_axis_off()
        ax.patch.set_visible(False)
        fig.text(*centre, f"{name}, Q = {grasp['quality']:.2g}", ha="center", va="bottom",
                 fontsize=13)
    model = doc["model"]
    fig.suptitle(f"{_object_name(doc['object']['source'])}, {model['fingers']} fingers, "
                 f"{_label_part('mu', model['mu'], model)}: restart {restart}", fontsize=14)
    fig.legend(handles=_grasp_legend("edges" in contacts[0]), loc="lower center",
               ncol=4 if size[0] > 9 else 2, frameon=False, fontsize=10)
    fig.savefig(out_path, dpi=DPI)
    return out_path


def _draw_contacts(ax, contacts, eye, length):
    """Contact markers, inward-normal arrows of `length` ending at each contact, cone edges."""
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    facing = -contacts["normals"] @ eye > 0
    for mask, filled in ((~facing, False), (facing, True)):
        if not mask.any():
            continue
        p, n = contacts["points"][mask], contacts["normals"][mask]
        alpha = 1.0 if filled else 0.55
        if "edges" in contacts:                               # the cone opens outwards from p
            tips = p[:, None] - 0.8 * length * contacts["edges"][mask]        # (k, m, 3)
            nxt = np.roll(tips, -1, axis=1)
            faces = np.stack([np.broadcast_to(p[:, None], tips.shape), tips, nxt], 2)
            ax.add_collection3d(Poly3DCollection(faces.reshape(-1, 3, 3), facecolors="#f5a623",
                                                 edgecolors="none", alpha=0.35 * alpha, zorder=3))
            ax.add_collection3d(Line3DCollection(np.stack([tips, nxt], 2).reshape(-1, 2, 3),
                                                 colors="#c87800", linewidths=0.9, alpha=alpha,
                                                 zorder=3))
        ax.quiver(*p.T, *n.T, length=length, normalize=True, pivot="tip", color="#1f3a93",
                  linewidth=1.6, arrow_length_ratio=0.3, alpha=alpha, zorder=4)
        ax.scatter(*p.T, s=70, marker="o", depthshade=False, zorder=5, linewidths=1.6,
                   facecolors="#d62728" if filled else "white", edgecolors="#d62728", alpha=alpha)


def _layout(extent, elev, azim):
    """Figure size (w, h) in inches, two axes rects and two title anchors for (K, 3) `extent`.

    Axes3D boxes are square; matplotlib scales a box of aspect `a` to 1.8295 a / |a| and an
    orthographic axes spans 1.76 of those units. The squares overlap so that the two objects'
    projections, not the squares, sit side by side, 0.5 in apart.
    """
    low, high = extent.min(0), extent.max(0)
    box = (high - low) * 1.8295 / np.linalg.norm(high - low)
    unit = (extent - low) / np.maximum(high - low, 1e-300) * box - box / 2
    _, right, up = _camera(elev, azim)
    (u0, u1), (v0, v1) = [(np.min(unit @ d), np.max(unit @ d)) for d in (right, up)]
    inch = min(4.4 / (v1 - v0), 5.0 / (u1 - u0))               # inches per box unit
    w, h, side = inch * (u1 - u0), inch * (v1 - v0), 1.76 * inch
    w = max(w, 2.8)  # a tall, narrow object still leaves room for the titles
    width, height = 2 * w + 0.8, h + 1.65
    rects, titles = [], []
    for x in (0.15 + w / 2, 0.65 + 1.5 * w):                   # the objects' centres
        cx, cy = x - inch * (u0 + u1) / 2, 0.75 + h / 2 - inch * (v0 + v1) / 2
        rects.append([(cx - side / 2) / width, (cy - side / 2) / height,
                      side / width, side / height])
        titles.append((x / width, (0.83 + h) / height))
    return (width, height), rects, titles


# ---------------------------------------------------------------- plot_results' three figures

def _initial_vs_final(figure, data, title):
    panels = _panels(data)
    fig = figure((5.2 * len(panels) + 0.4, 5.6))
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    q_all = np.concatenate([np.r_[d["q0"], d["q1"]] for d in data.values()])
    log = q_all.max() / q_all.min() > 20
    low, high = (q_all.min() / 1.6, q_all.max() * 1.6) if log else (0, q_all.max() * 1.08)
    for ax, (panel, groups) in zip(axes, panels.items()):
        ax.plot([low, high], [low, high], color="0.35", lw=1, ls="--", zorder=1, label="y = x")
        for factor in (10, 100, 1000) if log else ():       # guides to read improvement off
            if factor * low < high / 3:
                ax.plot([low, high / factor], [factor * low, high], color="0.75", lw=0.7, ls=":")
                ax.text(low * 1.5, factor * low * 2.2, f"×{factor}", rotation=45, fontsize=7,
                        color="0.55", ha="left", va="bottom", rotation_mode="anchor")
        for g in groups:
            d = data[g]
            ax.scatter(d["q0"], d["q1"], s=22, alpha=0.8, edgecolors="white", linewidths=0.4,
                       zorder=2, **d["style"], label=f"{_prefix(d['short'])}"
                       f"n = {len(d['q0'])}, mean {d['q0'].mean():.2g} → {d['q1'].mean():.2g}")
        if log:
            ax.set(xscale="log", yscale="log")
        ax.set(xlim=(low, high), ylim=(low, high), aspect="equal", title=panel,
               xlabel=f"initial {QUALITY}", ylabel=f"final {QUALITY}")
        ax.grid(True, which="major", color="0.92", lw=0.6)
        ax.legend(loc="lower right", fontsize=8, framealpha=0.9)
    fig.suptitle(f"Initial vs final quality\n{title}", fontsize=11)
    return fig


def _quality_vs_iteration(figure, data, title):
    from matplotlib.lines import Line2D

    panels = _panels(data)
    fig = figure((6.4 * len(panels), 4.6))
    axes = fig.subplots(1, len(panels), squeeze=False, sharey=True)[0]
    for ax, (panel, groups) in zip(axes, panels.items()):
        for g in groups:
            d = data[g]
            runs = [np.asarray(h, float) for h in d["history"] if len(h)]
            if not runs:
                continue
            longest = max(map(len, runs))
            held = np.array([np.pad(h, (0, longest - len(h)), mode="edge") for h in runs])
            for h in runs:
                ax.plot(np.arange(len(h)), h, color=d["style"]["color"], lw=0.6, alpha=0.25)
            ax.plot(np.arange(longest), np.median(held, 0), color=d["style"]["color"], lw=2.6,
                    zorder=3, label=f"{_prefix(d['short'])}median of {len(runs)} restarts")
        handles = ax.get_legend_handles_labels()[0]
        handles.append(Line2D([], [], color="0.5", lw=0.6, label="one restart"))
        ax.set(yscale="log", title=panel, xlabel="Algorithm 2 iteration")
        ax.grid(True, color="0.92", lw=0.6)
        ax.legend(handles=handles, loc="lower right", fontsize=8, framealpha=0.9)
    axes[0].set_ylabel(QUALITY)
    fig.suptitle(f"Quality during Algorithm 2 (finished restarts held at their final Q)\n{title}",
                 fontsize=11)
    return fig


def _improvement_factor(figure, data, title):
    groups = list(data)[::-1]                             # first group at the top
    fig = figure((8.5, 1.6 + 0.75 * len(groups)))
    ax = fig.subplots()
    factors = [data[g]["q1"] / data[g]["q0"] for g in groups]
    grey = {"color": "0.3"}
    ax.boxplot(factors, **_horizontal(), widths=0.55, showfliers=False, whis=(5, 95),
               medianprops={"color": "black", "lw": 1.5}, boxprops=grey, whiskerprops=grey,
               capprops=grey)
    jitter = np.random.default_rng(0)
    for y, (g, f) in enumerate(zip(groups, factors), start=1):
        ax.scatter(f, y + jitter.uniform(-0.18, 0.18, len(f)), s=10, alpha=0.55, zorder=3,
                   color=data[g]["style"]["color"], edgecolors="none")
        ax.scatter([f.mean()], [y], marker="D", s=55, color="white", edgecolors="black", zorder=4,
                   label="mean" if y == 1 else None)
    ax.set_yticks(range(1, len(groups) + 1),
                  [f"{_prefix(data[g]['label'], chr(10))}mean ×{f.mean():.3g}, "
                   f"median ×{np.median(f):.3g}" for g, f in zip(groups, factors)], fontsize=9)
    ax.axvline(1, color="0.5", lw=0.8, ls=":")
    ax.set(xscale="log", ylim=(0.4, len(groups) + 0.6),
           xlabel=r"improvement factor $Q_\mathrm{final}\,/\,Q_\mathrm{initial}$ (log scale)")
    ax.grid(True, axis="x", which="major", color="0.92", lw=0.6)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1), fontsize=8, frameon=False,
              title="box: quartiles\nwhiskers: 5–95%", title_fontsize=8, alignment="left")
    ax.set_title(f"Improvement factor\n{title}", fontsize=11)
    return fig


def _panels(data):
    """{panel title: [group keys]} in first-seen order."""
    titles = dict.fromkeys(d["panel"] for d in data.values())
    return {p: [g for g, d in data.items() if d["panel"] == p] for p in titles}


# ---------------------------------------------------------------- reading results and sweeps

def _load_source(source):
    """(table: column -> list, histories: group key -> list of (K,) quality histories)."""
    if os.path.isdir(source):
        table = _read_parquet(os.path.join(source, "restarts.parquet"))
        keys = list(zip(*(table[c] for c in GROUP_COLUMNS)))
        cell_key = dict(zip(table["cell"], keys))
        histories = {}
        for path in sorted(glob.glob(os.path.join(source, "cells", "*.json"))):
            doc = _read_result(path)
            key = cell_key.get(os.path.splitext(os.path.basename(path))[0])   # cells/<cell>.json
            if key is not None:
                histories.setdefault(key, []).extend(_histories(doc))
        return table, histories
    doc = _read_result(source)
    table = _table_from_result(doc, os.path.splitext(os.path.basename(source))[0])
    return table, {next(zip(*(table[c] for c in GROUP_COLUMNS)), None): _histories(doc)}


def _read_parquet(path):
    try:
        import pyarrow.parquet as pq
    except ImportError:
        raise InputError("reading a sweep needs pyarrow: pip install pyarrow") from None
    try:
        table = pq.read_table(path).to_pydict()
    except (OSError, ValueError) as e:
        raise InputError(f"cannot read {path}: {str(e).splitlines()[0]}") from None
    missing = [c for c in (*GROUP_COLUMNS, "cell", "restart", "found", "q_initial", "q_final")
               if c not in table]
    if missing:
        raise InputError(f"{path} lacks the columns {', '.join(missing)}")
    return table


def _read_result(path):
    try:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
    except OSError as e:
        raise InputError(f"cannot read {path}: {e.strerror or e}") from None
    except ValueError:
        raise InputError(f"{path} is not a JSON file (expected {SCHEMA})") from None
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        got = doc.get("schema") if isinstance(doc, dict) else type(doc).__name__
        raise InputError(f"{path} is not a {SCHEMA} file (schema: {got!r})")
    if not all(k in doc for k in ("object", "model", "runs")) or not doc["runs"]:
        raise InputError(f"{path} has no runs, or lacks its object or model")
    return doc


def _table_from_result(doc, cell):
    """A result file's runs as the sweep table's columns (strategy "-" and seed -1: unknown)."""
    model, nan = doc["model"], float("nan")
    fixed = {"cell": cell, "object": _object_name(doc["object"]["source"]),
             "fingers": model["fingers"], "mu": float(model["mu"]),
             "cone_edges": model["cone_edges"], "strategy": "-", "seed": -1}
    rows = []
    for r in doc["runs"]:
        f = bool(r["found"])
        rows.append({**fixed, "restart": r["restart"], "found": f, "status": r["status"],
                     "q_initial": r["initial"]["quality"] if f else nan,
                     "q_final": r["final"]["quality"] if f else nan,
                     "alg1_iterations": r["alg1"]["iterations"],
                     "alg2_iterations": r["alg2"]["iterations"] if f else 0,
                     "alg1_completions": r["alg1"]["fc_grasps"], "seconds": nan,
                     "contacts_initial": r["initial"]["contacts"] if f else [],
                     "contacts_final": r["final"]["contacts"] if f else []})
    return {c: [row[c] for row in rows] for c in rows[0]}


def _histories(doc):
    return [r["alg2"]["history"] for r in doc["runs"] if r.get("found") and "alg2" in r]


# ---------------------------------------------------------------- labels and small helpers

def _label(key, columns, strategy=""):
    """A group key's values in `columns`, readable: "knight, 7 fingers, frictionless, best"."""
    values = dict(zip(GROUP_COLUMNS, key))
    parts = [_label_part(c, values[c], values) for c in columns]
    return ", ".join(strategy + p if c == "strategy" else p for c, p in zip(columns, parts) if p)


def _label_part(column, value, values):
    if column == "fingers":
        return f"{value} fingers"
    if column == "mu":
        return "frictionless" if float(value) == 0 else f"μ = {float(value):g}"
    if column == "cone_edges":
        return f"m = {value}" if float(values["mu"]) > 0 else ""
    if column == "strategy":
        return "" if value in ("-", "", None) else str(value)
    return _object_name(value)


def _prefix(label, sep=": "):
    return label + sep if label else ""


def _object_name(source):
    """"knight" for "knight" or ".../knight.stl"; "011_banana" for ".../011_banana/textured.obj"."""
    parts = [os.path.splitext(p)[0] for p in reversed(re.split(r"[\\/]", str(source))) if p]
    return next((p for p in parts if p.lower() not in _GENERIC_NAMES), parts[0] if parts else "")


def _matplotlib():
    """A function (size, layout) -> Figure on the Agg canvas; InputError without matplotlib."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise InputError("figures need matplotlib: pip install 'jaxgrasp[plot]'") from None
    return lambda size, layout="constrained": FigureCanvasAgg(Figure(size, layout=layout)).figure


def _grasp_legend(frictional):
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], ls="", marker="o", ms=8, color="#d62728", label="contact"),
               Line2D([], [], ls="", marker="o", ms=8, mfc="white", mec="#d62728",
                      label="contact on the far side"),
               Line2D([], [], color="#1f3a93", lw=1.6, label="inward normal")]
    if frictional:
        handles.append(Line2D([], [], color="#e08a00", lw=1, label="friction cone edges"))
    return handles


def _horizontal():
    """boxplot's keyword for horizontal boxes: `orientation` from matplotlib 3.10, else `vert`."""
    import matplotlib

    new = tuple(int(x) for x in re.findall(r"\d+", matplotlib.__version__)[:2]) >= (3, 10)
    return {"orientation": "horizontal"} if new else {"vert": False}


def _unit(v):
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-300)


def _camera(elev, azim):
    """(3, 3): towards matplotlib's camera at (elev, azim) degrees, then screen right and up."""
    e, a = math.radians(elev), math.radians(azim)
    return np.array([[math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)],
                     [-math.sin(a), math.cos(a), 0],
                     [-math.sin(e) * math.cos(a), -math.sin(e) * math.sin(a), math.cos(e)]])


def _best_view(outward, points):
    """(elev, azim) of a grid facing the most of the (k, 3) outward contact normals.

    Ties go to the view that faces them most squarely and shows the (N, 3) points broadside.
    """
    views = [(e, a) for e in (-30, -15, 0, 15, 30, 45, 60) for a in range(0, 360, 15)]
    rights = np.array([_camera(0, a)[1] for a in range(0, 360, 15)])
    spread = np.ptp(points @ rights.T, axis=0)                          # width seen from each azim

    def score(view):
        dots = outward @ _camera(*view)[0]
        return (np.sum(dots > 0.05), np.clip(dots, 0, None).mean()
                + 0.5 * spread[view[1] // 15] / spread.max() - 0.005 * abs(view[0] - 20))

    return max(views, key=score)


def _vertical_first(points):
    """A cyclic axis order (3,) putting a clearly longest extent of (N, 3) points up (last)."""
    extent = np.ptp(points, axis=0)
    order = np.argsort(extent)
    up = order[2] if extent[order[2]] > 1.5 * extent[order[1]] else 2
    return np.roll([0, 1, 2], 2 - up)


def _mesh_triangles(mesh, perm):
    """(F, 3, 3) triangles of a mesh or mesh path in axis order `perm`, and (F, 3) outward normals.

    Meshes over MAX_FACES faces are decimated by vertex clustering on a coarsening grid.
    """
    import trimesh

    if not isinstance(mesh, trimesh.Trimesh):
        try:
            mesh = trimesh.load(os.fspath(mesh), force="mesh")
        except Exception as e:  # trimesh raises many kinds
            raise InputError(f"cannot read the mesh {mesh}: {str(e).splitlines()[0]}") from None
    vertices, faces, cells = np.asarray(mesh.vertices, float), np.asarray(mesh.faces), 120
    if len(faces) == 0:
        raise InputError("the object mesh has no triangles")
    while len(faces) > MAX_FACES and cells >= 8:
        cell = np.floor(mesh.vertices / (np.ptp(mesh.vertices, axis=0).max() / cells))
        _, first, inverse = np.unique(cell, axis=0, return_index=True, return_inverse=True)
        merged = inverse.reshape(-1)[mesh.faces]
        vertices = np.asarray(mesh.vertices, float)[first]
        faces = merged[(np.diff(np.sort(merged, axis=1), axis=1) > 0).all(axis=1)]
        cells = int(cells * 0.75)
    tri = vertices[:, perm][faces]
    area = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    volume = np.sum(area * (tri.mean(1) - tri.mean((0, 1))))          # 6 V, < 0 if wound inwards
    return tri, _unit(area) * np.sign(volume or 1.0)
