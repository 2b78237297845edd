"""Statistics figures of result files and sweeps, after the paper's Figs. 7-12.

    plot_results("knight.json", "figs/")     # or a sweep folder: restarts.parquet and cells/*.json

matplotlib (and pyarrow, for sweeps) is imported only inside these functions. Figures are drawn
on the Agg canvas without pyplot, so a notebook's own backend and figures are left alone.
"""

from __future__ import annotations

import glob
import os
import re

import numpy as np

from jaxgrasp._src.errors import InputError
from jaxgrasp._src.results import quality_histories, read_result, table_rows

GROUP_COLUMNS = ("object", "fingers", "mu", "cone_edges", "strategy")
QUALITY = "largest-ball quality (torques / ρ)"
DPI = 200
MAX_PANEL_GROUPS = 6  # more groups than this (and several objects): one panel per object
_MARKERS = "osD^vP<>Xph*"
_GENERIC_NAMES = {
    "textured",
    "nontextured",
    "model",
    "model_normalized",
    "mesh",
    "models",
    "meshes",
    "google_16k",
    "google_64k",
    "google_512k",
    "poisson",
    "tsdf",
}


def plot_results(source: str | os.PathLike, out_dir: str | os.PathLike) -> list[str]:
    """Writes initial_vs_final, quality_vs_iteration and improvement_factor (PNG and SVG), and
    regions when the restarts have contact regions (region size and margin against q_min / Q),
    and simulation when they were simulated (MuJoCo's success against the final quality).

    Args:
      source: a `jaxgrasp.result/1` file, or a sweep folder holding `restarts.parquet` (one row
        per restart) and `cells/*.json` (one result file per cell).
      out_dir: the folder to write into (created if missing).
    Returns:
      The paths written.
    """
    figure = matplotlib_figure()
    table, histories = _load_source(os.fspath(source))
    keys = list(zip(*(table[c] for c in GROUP_COLUMNS)))
    groups = list(dict.fromkeys(keys))
    varying = [c for i, c in enumerate(GROUP_COLUMNS) if len({k[i] for k in groups}) > 1]
    split = len(groups) > MAX_PANEL_GROUPS and "object" in varying  # one panel per object
    ok = (
        np.asarray(table["found"], bool)
        & (np.asarray(table["q_initial"], float) > 0)
        & np.isfinite(np.asarray(table["q_final"], float))
    )
    rows = {g: [i for i in np.flatnonzero(ok) if keys[i] == g] for g in groups}
    look = {g: g[1:] if split else g for g in groups}  # alike across object panels
    looks = list(dict.fromkeys(look.values()))
    data = {
        g: {
            "q0": np.array([table["q_initial"][i] for i in rows[g]]),
            "q1": np.array([table["q_final"][i] for i in rows[g]]),
            "history": histories.get(g, []),
            "regions": _region_data(table, rows[g]),
            "sim": _simulation_data(table, rows[g]),
            "label": _label(g, varying),
            "short": _label(g, [c for c in varying if c != "object" or not split]),
            "panel": g[0] if split else "",
            "style": {
                "color": f"C{looks.index(look[g]) % 10}",
                "marker": _MARKERS[looks.index(look[g]) % len(_MARKERS)],
            },
        }
        for g in groups
        if rows[g]
    }
    if not data:
        raise InputError(f"{source}: no restart found an FC grasp; there is nothing to plot")
    title = _label(groups[0], [c for c in GROUP_COLUMNS if c not in varying], "strategy ")
    title += f"{' · ' if title else ''}{int(ok.sum())} of {len(keys)} restarts with an FC grasp"
    os.makedirs(out_dir, exist_ok=True)
    paths = []
    figures = [
        ("initial_vs_final", _initial_vs_final),
        ("quality_vs_iteration", _quality_vs_iteration),
        ("improvement_factor", _improvement_factor),
    ]
    if any(d["regions"] for d in data.values()):
        figures.append(("regions", _regions))
    if any(len(d["sim"][0]) for d in data.values()):
        figures.append(("simulation", _simulation))
    for name, draw in figures:
        fig = draw(figure, data, title)
        for ext in ("png", "svg"):
            paths.append(os.path.join(out_dir, f"{name}.{ext}"))
            fig.savefig(paths[-1], dpi=DPI, bbox_inches="tight")
    return paths


def _initial_vs_final(figure, data, title):
    panels = _panels(data)
    fig = figure((5.2 * len(panels) + 0.4, 5.6))
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    q_all = np.concatenate([np.r_[d["q0"], d["q1"]] for d in data.values()])
    log = q_all.max() / q_all.min() > 20
    low, high = (q_all.min() / 1.6, q_all.max() * 1.6) if log else (0, q_all.max() * 1.08)
    for ax, (panel, groups) in zip(axes, panels.items()):
        ax.plot([low, high], [low, high], color="0.35", lw=1, ls="--", zorder=1, label="y = x")
        for factor in (10, 100, 1000) if log else ():  # guides to read improvement off
            if factor * low < high / 3:
                ax.plot([low, high / factor], [factor * low, high], color="0.75", lw=0.7, ls=":")
                ax.text(
                    low * 1.5,
                    factor * low * 2.2,
                    f"×{factor}",
                    rotation=45,
                    fontsize=7,
                    color="0.55",
                    ha="left",
                    va="bottom",
                    rotation_mode="anchor",
                )
        for g in groups:
            d = data[g]
            ax.scatter(
                d["q0"],
                d["q1"],
                s=22,
                alpha=0.8,
                edgecolors="white",
                linewidths=0.4,
                zorder=2,
                **d["style"],
                label=f"{_prefix(d['short'])}"
                f"n = {len(d['q0'])}, mean {d['q0'].mean():.2g} → {d['q1'].mean():.2g}",
            )
        if log:
            ax.set(xscale="log", yscale="log")
        ax.set(
            xlim=(low, high),
            ylim=(low, high),
            aspect="equal",
            title=panel,
            xlabel=f"initial {QUALITY}",
            ylabel=f"final {QUALITY}",
        )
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
            ax.plot(
                np.arange(longest),
                np.median(held, 0),
                color=d["style"]["color"],
                lw=2.6,
                zorder=3,
                label=f"{_prefix(d['short'])}median of {len(runs)} restarts",
            )
        handles = ax.get_legend_handles_labels()[0]
        handles.append(Line2D([], [], color="0.5", lw=0.6, label="one restart"))
        ax.set(yscale="log", title=panel, xlabel="Algorithm 2 iteration")
        ax.grid(True, color="0.92", lw=0.6)
        ax.legend(handles=handles, loc="lower right", fontsize=8, framealpha=0.9)
    axes[0].set_ylabel(QUALITY)
    fig.suptitle(
        f"Quality during Algorithm 2 (finished restarts held at their final Q)\n{title}",
        fontsize=11,
    )
    return fig


def _improvement_factor(figure, data, title):
    groups = list(data)[::-1]  # first group at the top
    fig = figure((8.5, 1.6 + 0.75 * len(groups)))
    ax = fig.subplots()
    factors = [data[g]["q1"] / data[g]["q0"] for g in groups]
    grey = {"color": "0.3"}
    ax.boxplot(
        factors,
        **_horizontal(),
        widths=0.55,
        showfliers=False,
        whis=(5, 95),
        medianprops={"color": "black", "lw": 1.5},
        boxprops=grey,
        whiskerprops=grey,
        capprops=grey,
    )
    jitter = np.random.default_rng(0)
    for y, (g, f) in enumerate(zip(groups, factors), start=1):
        ax.scatter(
            f,
            y + jitter.uniform(-0.18, 0.18, len(f)),
            s=10,
            alpha=0.55,
            zorder=3,
            color=data[g]["style"]["color"],
            edgecolors="none",
        )
        ax.scatter(
            [f.mean()],
            [y],
            marker="D",
            s=55,
            color="white",
            edgecolors="black",
            zorder=4,
            label="mean" if y == 1 else None,
        )
    ax.set_yticks(
        range(1, len(groups) + 1),
        [
            f"{_prefix(data[g]['label'], chr(10))}mean ×{f.mean():.3g}, median ×{np.median(f):.3g}"
            for g, f in zip(groups, factors)
        ],
        fontsize=9,
    )
    ax.axvline(1, color="0.5", lw=0.8, ls=":")
    ax.set(
        xscale="log",
        ylim=(0.4, len(groups) + 0.6),
        xlabel=r"improvement factor $Q_\mathrm{final}\,/\,Q_\mathrm{initial}$ (log scale)",
    )
    ax.grid(True, axis="x", which="major", color="0.92", lw=0.6)
    ax.legend(
        loc="upper left",
        bbox_to_anchor=(1.01, 1),
        fontsize=8,
        frameon=False,
        title="box: quartiles\nwhiskers: 5–95%",
        title_fontsize=8,
        alignment="left",
    )
    ax.set_title(f"Improvement factor\n{title}", fontsize=11)
    return fig


def _region_data(table, rows):
    """{ratio: (mean points per region (K,), median finger margin (K,))} over the rows'
    restarts."""
    out = {}
    for i in rows:
        ratios = (table.get("region_ratios") or [[]] * (i + 1))[i] or []
        for k, ratio in enumerate(ratios):
            sizes, margins = out.setdefault(float(ratio), ([], []))
            sizes.append(table["region_size_mean"][i][k])
            margins.append(table["region_margin_median"][i][k])
    return {r: (np.array(a, float), np.array(b, float)) for r, (a, b) in sorted(out.items())}


def _simulation_data(table, rows):
    """(final qualities (K,), share of disturbances held (K,), held all (K,)) of the simulated
    restarts among rows."""
    held = table.get("sim_held") or [None] * len(table["q_final"])
    keep = [i for i in rows if held[i] is not None and np.isfinite(held[i])]
    return (
        np.array([table["q_final"][i] for i in keep], float),
        np.array([held[i] for i in keep], float),
        np.array([bool(table["sim_success"][i]) for i in keep], bool),
    )


def _simulation(figure, data, title):
    """MuJoCo's verdict against the final quality: each grasp's share of the twelve disturbances
    held, and the success rate (all twelve held) per quality tercile."""
    fig = figure((7.5, 4.8))
    ax = fig.subplots()
    for d in data.values():
        q, held, success = d["sim"]
        if not len(q):
            continue
        ax.scatter(q, held, s=20, alpha=0.6, edgecolors="none", **d["style"])
        order = np.argsort(q)
        thirds = [part for part in np.array_split(order, min(3, len(q))) if len(part)]
        ax.plot(
            [np.median(q[t]) for t in thirds],
            [np.mean(success[t]) for t in thirds],
            color=d["style"]["color"],
            lw=2,
            label=f"{_prefix(d['label'])}{np.mean(success):.0%} of {len(q)} held all",
        )
    ax.set(
        xlabel=f"final {QUALITY}",
        ylabel="held (dots: share of the 12 disturbances; line: success rate per tercile)",
        ylim=(-0.05, 1.05),
    )
    ax.grid(True, color="0.92", lw=0.6)
    ax.legend(fontsize=8, framealpha=0.9)
    ax.set_title(f"MuJoCo: do the grasps hold?\n{title}", fontsize=11)
    return fig


def _regions(figure, data, title):
    """Region size and margin against q_min / Q: what a finger may miss, for what it keeps."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    fig = figure((11.5, 4.6))
    size_ax, margin_ax = fig.subplots(1, 2)
    for d in data.values():
        if not d["regions"]:
            continue
        ratios = np.array(list(d["regions"]))
        for ax, k in ((size_ax, 0), (margin_ax, 1)):
            values = [v[k][np.isfinite(v[k])] for v in d["regions"].values()]
            keep = np.array([len(v) > 0 for v in values])
            if not keep.any():
                continue
            q = np.array([np.percentile(v, (25, 50, 75)) for v in values if len(v)])
            x = ratios[keep]
            ax.fill_between(x, q[:, 0], q[:, 2], color=d["style"]["color"], alpha=0.15, lw=0)
            ax.plot(
                x,
                q[:, 1],
                lw=2,
                color=d["style"]["color"],
                marker=d["style"]["marker"],
                label=f"{_prefix(d['label'])}{len(values[0])} grasps",
            )
    size_ax.set(
        yscale="log",
        xlabel="q_min / Q (the quality every pick keeps, relative to the grasp's)",
        ylabel="points per region (mean over the fingers)",
        title="Region size",
    )
    margin_ax.set(
        yscale="log",
        xlabel="q_min / Q",
        ylabel="finger margin, median over the fingers (object units)",
        title="Positioning error a finger tolerates",
    )
    for ax in (size_ax, margin_ax):
        ax.yaxis.set_major_locator(LogLocator(subs=(1, 2, 5)))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.grid(True, which="major", color="0.92", lw=0.6)
        ax.legend(fontsize=8, framealpha=0.9, title="median, band: quartiles", title_fontsize=8)
    fig.suptitle(f"Independent contact regions\n{title}", fontsize=11)
    return fig


def _panels(data):
    """{panel title: [group keys]} in first-seen order."""
    titles = dict.fromkeys(d["panel"] for d in data.values())
    return {p: [g for g, d in data.items() if d["panel"] == p] for p in titles}


def _load_source(source):
    """(table: column -> list, histories: group key -> list of (K,) quality histories)."""
    if os.path.isdir(source):
        table = _read_parquet(os.path.join(source, "restarts.parquet"))
        keys = list(zip(*(table[c] for c in GROUP_COLUMNS)))
        cell_key = dict(zip(table["cell"], keys))
        histories = {}
        for path in sorted(glob.glob(os.path.join(source, "cells", "*.json"))):
            doc = read_result(path)
            key = cell_key.get(os.path.splitext(os.path.basename(path))[0])  # cells/<cell>.json
            if key is not None:
                histories.setdefault(key, []).extend(quality_histories(doc))
        return table, histories
    doc = read_result(source)
    # A result file is one cell, of unknown strategy ("-") and seed (-1).
    table = table_rows(
        doc,
        cell=os.path.splitext(os.path.basename(source))[0],
        object=object_name(doc["object"]["source"]),
        strategy="-",
        seed=-1,
        seconds=float("nan"),
    )
    return table, {next(zip(*(table[c] for c in GROUP_COLUMNS)), None): quality_histories(doc)}


def _read_parquet(path):
    try:
        import pyarrow.parquet as pq
    except ImportError:
        raise InputError("reading a sweep needs pyarrow: pip install pyarrow") from None
    try:
        table = pq.read_table(path).to_pydict()
    except (OSError, ValueError) as e:
        raise InputError(f"cannot read {path}: {str(e).splitlines()[0]}") from None
    missing = [
        c
        for c in (*GROUP_COLUMNS, "cell", "restart", "found", "q_initial", "q_final")
        if c not in table
    ]
    if missing:
        raise InputError(f"{path} lacks the columns {', '.join(missing)}")
    return table


def _label(key, columns, strategy=""):
    """A group key's values in `columns`, readable: "knight, 7 fingers, frictionless, best"."""
    values = dict(zip(GROUP_COLUMNS, key))
    parts = [label_part(c, values[c], values) for c in columns]
    return ", ".join(strategy + p if c == "strategy" else p for c, p in zip(columns, parts) if p)


def label_part(column, value, values):
    if column == "fingers":
        return f"{value} fingers"
    if column == "mu":
        return "frictionless" if float(value) == 0 else f"μ = {float(value):g}"
    if column == "cone_edges":
        return f"m = {value}" if float(values["mu"]) > 0 else ""
    if column == "strategy":
        return "" if value in ("-", "", None) else str(value)
    return object_name(value)


def _prefix(label, sep=": "):
    return label + sep if label else ""


def object_name(source):
    """A readable name: "knight" for "knight" or ".../knight.stl"; "011_banana" for
    ".../011_banana/textured.obj"."""
    parts = [os.path.splitext(p)[0] for p in reversed(re.split(r"[\\/]", str(source))) if p]
    return next((p for p in parts if p.lower() not in _GENERIC_NAMES), parts[0] if parts else "")


def matplotlib_figure():
    """A function (size, layout) -> Figure on the Agg canvas; InputError without matplotlib."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise InputError("figures need matplotlib: pip install 'jaxgrasp[plot]'") from None
    return lambda size, layout="constrained": FigureCanvasAgg(Figure(size, layout=layout)).figure


def _horizontal():
    """boxplot's keyword for horizontal boxes: `orientation` from matplotlib 3.10, else `vert`."""
    import matplotlib

    new = tuple(int(x) for x in re.findall(r"\d+", matplotlib.__version__)[:2]) >= (3, 10)
    return {"orientation": "horizontal"} if new else {"vert": False}
