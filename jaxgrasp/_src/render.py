"""3-D pictures of grasps on their object (the paper's Figs. 7, 9 and 11).

    show_grasp("knight.json", restart=0, out_path="figs/knight_0.png")

matplotlib is imported only inside these functions, and drawn on the Agg canvas without pyplot.
"""

from __future__ import annotations

import math
import os
import typing

import numpy as np

from jaxgrasp._src.errors import InputError

if typing.TYPE_CHECKING:  # imported where it is used: loading trimesh takes a while
    import trimesh
from jaxgrasp._src.plots import DPI, label_part, matplotlib_figure, object_name
from jaxgrasp._src.results import read_result

MAX_FACES = 12000  # meshes with more faces are decimated by vertex clustering for drawing


def show_grasp(
    result_path: str | os.PathLike,
    restart: int,
    out_path: str | os.PathLike,
    *,
    object_mesh: trimesh.Trimesh | str | os.PathLike | None = None,
    ratio: float | None = None,
) -> str:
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
      ratio: when the run has contact regions, tint those of this ratio q_min / Q (default the
        first in the file).
    Returns:
      out_path.
    """
    figure = matplotlib_figure()
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    out_path = os.fspath(out_path)
    if os.path.splitext(out_path)[1].lower() not in (".png", ".svg"):
        raise InputError(f"out_path must end in .png or .svg, got {out_path!r}")
    doc = read_result(result_path)
    run = next((r for r in doc["runs"] if r.get("restart") == restart), None)
    if run is None:
        have = [r.get("restart", -1) for r in doc["runs"]]
        raise InputError(
            f"restart {restart} is not in {result_path} (it has restarts {min(have)}..{max(have)})"
        )
    if not run.get("found"):
        raise InputError(
            f"restart {restart} in {result_path} found no FC grasp "
            f"(status {run.get('status')}); there is nothing to show"
        )
    points = np.asarray(doc["object"]["points"], float)
    perm = _vertical_first(points)  # plot axes (x, y, up) as a rotation
    points = points[:, perm]
    length = 0.1 * float(np.ptp(points, axis=0).max())
    grasps = [run["initial"], run["final"]]
    contacts = [
        {
            k: np.asarray(g[k], float)[..., perm]  # (n, 3) and (n, m, 3)
            for k in ("points", "normals", "edges")
            if k in g
        }
        for g in grasps
    ]
    regions = _regions_block(run, ratio, result_path)
    elev, azim = _best_view(-np.concatenate([c["normals"] for c in contacts]), points)
    eye, right, up = _camera(elev, azim)
    if object_mesh is not None:
        surface, outward = _mesh_triangles(object_mesh, perm)
    else:
        surface, outward = points, -np.asarray(doc["object"]["normals"], float)[:, perm]
    front = outward @ eye > 0  # back faces of a closed surface are hidden
    lit = np.clip(outward[front] @ _unit(eye + 0.2 * up - 0.45 * right), 0, 1)  # light at left
    shade = (0.3 if object_mesh is not None else 0.15) + 0.65 * lit**0.7
    grey = np.column_stack([shade, shade, shade * 1.03, np.ones_like(shade)]).clip(0, 1)
    extent = np.concatenate(
        [surface.reshape(-1, 3), points, *(c["points"] - length * c["normals"] for c in contacts)]
    )
    low, high = extent.min(0), extent.max(0)
    size, rects, centres = _layout(extent, elev, azim)

    fig = figure(size, layout=None)
    for name, grasp, c, rect, centre in zip(("initial", "final"), grasps, contacts, rects, centres):
        ax = fig.add_axes(rect, projection="3d", computed_zorder=False)
        if object_mesh is not None:
            ax.add_collection3d(
                Poly3DCollection(
                    surface[front], facecolors=grey, edgecolors=grey, linewidths=0.2, zorder=1
                )
            )
        else:
            ax.scatter(
                *surface[front].T,
                c=grey,
                s=float(np.clip(25000 / len(points), 2, 20)),
                marker="o",
                edgecolors="none",
                depthshade=False,
                zorder=1,
            )
        if regions is not None and regions.get("grasp", "final") == name:
            _draw_regions(ax, regions, points, object_mesh, perm, eye)
        _draw_contacts(ax, c, eye, length, size=30 if regions is not None else 70)
        ax.set(xlim=(low[0], high[0]), ylim=(low[1], high[1]), zlim=(low[2], high[2]))
        ax.set_box_aspect(high - low + 1e-9 * length)
        ax.set_proj_type("ortho")
        ax.view_init(elev=elev, azim=azim)
        ax.set_axis_off()
        ax.patch.set_visible(False)
        fig.text(
            *centre, f"{name}, Q = {grasp['quality']:.2g}", ha="center", va="bottom", fontsize=13
        )
    model = doc["model"]
    fig.suptitle(
        f"{object_name(doc['object']['source'])}, {model['fingers']} fingers, "
        f"{label_part('mu', model['mu'], model)}: restart {restart}",
        fontsize=14,
    )
    handles = _grasp_legend("edges" in contacts[0])
    if regions is not None:
        handles += _regions_legend(regions, model["fingers"])
    fig.legend(
        handles=handles,
        loc="lower center",
        ncol=4 if size[0] > 9 else 2,
        frameon=False,
        fontsize=10,
    )
    fig.savefig(out_path, dpi=DPI)
    return out_path


def _draw_contacts(ax, contacts, eye, length, size=70):
    """Contact markers (`size` points²), inward-normal arrows of `length` ending at each
    contact, cone edges."""
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    facing = -contacts["normals"] @ eye > 0
    for mask, filled in ((~facing, False), (facing, True)):
        if not mask.any():
            continue
        p, n = contacts["points"][mask], contacts["normals"][mask]
        alpha = 1.0 if filled else 0.55
        if "edges" in contacts:  # the cone opens outwards from p
            tips = p[:, None] - 0.8 * length * contacts["edges"][mask]  # (k, m, 3)
            nxt = np.roll(tips, -1, axis=1)
            faces = np.stack([np.broadcast_to(p[:, None], tips.shape), tips, nxt], 2)
            ax.add_collection3d(
                Poly3DCollection(
                    faces.reshape(-1, 3, 3),
                    facecolors="#f5a623",
                    edgecolors="none",
                    alpha=0.35 * alpha,
                    zorder=3,
                )
            )
            ax.add_collection3d(
                Line3DCollection(
                    np.stack([tips, nxt], 2).reshape(-1, 2, 3),
                    colors="#c87800",
                    linewidths=0.9,
                    alpha=alpha,
                    zorder=3,
                )
            )
        ax.quiver(
            *p.T,
            *n.T,
            length=length,
            normalize=True,
            pivot="tip",
            color="#1f3a93",
            linewidth=1.6,
            arrow_length_ratio=0.3,
            alpha=alpha,
            zorder=4,
        )
        ax.scatter(
            *p.T,
            s=size,
            marker="o",
            depthshade=False,
            zorder=5,
            linewidths=1.6,
            facecolors="#d62728" if filled else "white",
            edgecolors="#d62728",
            alpha=alpha,
        )


def _regions_block(run, ratio, result_path):
    """The run's regions of `ratio` (None: the first), None when it has none."""
    blocks = run.get("regions") or []
    if ratio is None:
        return blocks[0] if blocks else None
    for block in blocks:
        if block.get("ratio") is not None and abs(block["ratio"] - ratio) < 1e-12:
            return block
    have = ", ".join(f"{b['ratio']:g}" for b in blocks if b.get("ratio") is not None) or "none"
    raise InputError(f"{result_path} has no regions at ratio {ratio:g} (it has: {have})")


REGION_COLOURS = (
    "#1f77b4",
    "#2ca02c",
    "#9467bd",
    "#ff7f0e",
    "#17becf",
    "#e377c2",
    "#8c564b",
    "#bcbd22",
    "#7f7f7f",
)


def _draw_regions(ax, regions, points, object_mesh, perm, eye):
    """Each finger's contact region in its own colour: its triangles when the mesh's faces are
    the result's points, else its points. A contact without a hull vertex (its region is the
    whole surface) is not tinted: the legend says so."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    triangles, orientation = _point_triangles(object_mesh, perm, len(points))
    for i, (region, free) in enumerate(zip(regions["contacts"], regions["unconstrained"])):
        if free:
            continue
        colour = REGION_COLOURS[i % len(REGION_COLOURS)]
        idx = np.asarray(region, dtype=np.int64)
        if triangles is not None:
            tri = triangles[idx]
            normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            facing = tri[(normal @ eye) * orientation > 0]
            ax.add_collection3d(
                Poly3DCollection(
                    facing, facecolors=colour, edgecolors=colour, linewidths=0.4, zorder=2
                )
            )
        else:
            ax.scatter(
                *points[idx].T, s=14, c=colour, edgecolors="none", depthshade=False, zorder=2
            )


def _point_triangles(mesh, perm, n_points):
    """(N, 3, 3) triangles of a mesh whose faces are the result's N points, and the sign that
    makes their right-hand normals point outward; (None, 0) for another mesh or none."""
    if mesh is None:
        return None, 0.0
    import trimesh

    if not isinstance(mesh, trimesh.Trimesh):
        try:
            mesh = trimesh.load(os.fspath(mesh), force="mesh")
        except Exception:  # _mesh_triangles has reported a bad file already
            return None, 0.0
    if len(mesh.faces) != n_points:
        return None, 0.0
    tri = np.asarray(mesh.vertices, float)[:, perm][np.asarray(mesh.faces)]
    area = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    volume = np.sum(area * (tri.mean(1) - tri.mean((0, 1))))
    return tri, float(np.sign(volume or 1.0))


def _regions_legend(regions, fingers):
    from matplotlib.patches import Patch

    target = f"q ≥ {regions['ratio']:g} Q" if regions.get("ratio") is not None else "the target"
    free = sum(regions["unconstrained"])
    label = f"finger regions: any one point each keeps {target}"
    if free:
        label += f" ({free} untinted: the whole surface)"
    return [Patch(facecolor=REGION_COLOURS[0], edgecolor="none", label=label)]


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
    inch = min(4.4 / (v1 - v0), 5.0 / (u1 - u0))  # inches per box unit
    w, h, side = inch * (u1 - u0), inch * (v1 - v0), 1.76 * inch
    w = max(w, 2.8)  # a tall, narrow object still leaves room for the titles
    width, height = 2 * w + 0.8, h + 1.65
    rects, titles = [], []
    for x in (0.15 + w / 2, 0.65 + 1.5 * w):  # the objects' centres
        cx, cy = x - inch * (u0 + u1) / 2, 0.75 + h / 2 - inch * (v0 + v1) / 2
        rects.append(
            [(cx - side / 2) / width, (cy - side / 2) / height, side / width, side / height]
        )
        titles.append((x / width, (0.83 + h) / height))
    return (width, height), rects, titles


def _grasp_legend(frictional):
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], ls="", marker="o", ms=8, color="#d62728", label="contact"),
        Line2D(
            [],
            [],
            ls="",
            marker="o",
            ms=8,
            mfc="white",
            mec="#d62728",
            label="contact on the far side",
        ),
        Line2D([], [], color="#1f3a93", lw=1.6, label="inward normal"),
    ]
    if frictional:
        handles.append(Line2D([], [], color="#e08a00", lw=1, label="friction cone edges"))
    return handles


def _unit(v):
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-300)


def _camera(elev, azim):
    """(3, 3): towards matplotlib's camera at (elev, azim) degrees, then screen right and up."""
    e, a = math.radians(elev), math.radians(azim)
    return np.array(
        [
            [math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)],
            [-math.sin(a), math.cos(a), 0],
            [-math.sin(e) * math.cos(a), -math.sin(e) * math.sin(a), math.cos(e)],
        ]
    )


def _best_view(outward, points):
    """(elev, azim) of a grid facing the most of the (k, 3) outward contact normals.

    Ties go to the view that faces them most squarely and shows the (N, 3) points broadside.
    """
    views = [(e, a) for e in (-30, -15, 0, 15, 30, 45, 60) for a in range(0, 360, 15)]
    rights = np.array([_camera(0, a)[1] for a in range(0, 360, 15)])
    spread = np.ptp(points @ rights.T, axis=0)  # width seen from each azim

    def score(view):
        dots = outward @ _camera(*view)[0]
        return (
            np.sum(dots > 0.05),
            np.clip(dots, 0, None).mean()
            + 0.5 * spread[view[1] // 15] / spread.max()
            - 0.005 * abs(view[0] - 20),
        )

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
    volume = np.sum(area * (tri.mean(1) - tri.mean((0, 1))))  # 6 V, < 0 if wound inwards
    return tri, _unit(area) * np.sign(volume or 1.0)
