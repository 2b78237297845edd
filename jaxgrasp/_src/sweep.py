"""Many-seed sweeps: a grid of objects x contact models x strategies x seeds, one cell each.

Every cell is a `synthesize` batch of restarts. A finished cell leaves two files in DIR/cells/,
its `jaxgrasp.result/1` JSON and its rows as Parquet, each written to a temporary name and
renamed, Parquet last: a cell counts as done exactly when its Parquet file exists, so a sweep
killed at any moment (SIGKILL too) and run again recomputes only unfinished cells and never
reads a partial file. DIR/restarts.parquet, one row per restart in grid order, is rebuilt from
the finished cells after each one. Restart i of a cell draws only from (seed, i), so the table
is the same whatever the executor or the number of workers, but for the wall-clock `seconds`.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import itertools
import os
import re
import time
import typing

from jaxgrasp._src.checks import check_count
from jaxgrasp._src.contact import ContactModel
from jaxgrasp._src.errors import InputError
from jaxgrasp._src.regions import check_ratio
from jaxgrasp._src.results import (
    COLUMNS,
    add_simulation,
    arrow_table,
    table_rows,
    write_json,
)
from jaxgrasp._src.stored import write_atomic

if typing.TYPE_CHECKING:  # pyarrow is imported where it is used
    import pyarrow

EXECUTORS = ("local", "dask")
SCHEDULER_TIMEOUT_S = 10


@dataclasses.dataclass(frozen=True)
class Cell:
    """One batch of restarts of the grid."""

    object: str
    fingers: int
    mu: float
    cone_edges: int
    strategy: str
    seed: int
    restarts: int
    regions: tuple = ()  # ratios q_min / Q of the contact regions asked for
    simulate: bool = False  # MuJoCo's verdict on the final grasps

    @property
    def name(self) -> str:
        """A file name that identifies the cell (the object path is hashed, not spelled out)."""
        stem = re.sub(r"[^A-Za-z0-9]+", "-", os.path.splitext(os.path.basename(self.object))[0])
        tag = hashlib.sha1(self.object.encode()).hexdigest()[:6]
        regions = "_reg" + "-".join(f"{r:g}" for r in self.regions) if self.regions else ""
        regions += "_sim" if self.simulate else ""
        return (
            f"{stem}-{tag}_f{self.fingers}_mu{self.mu:g}_m{self.cone_edges}_"
            f"{self.strategy}_s{self.seed}_r{self.restarts}{regions}"
        )


def parse_model(text) -> ContactModel:
    """FINGERS:MU[:CONE_EDGES] -> ContactModel, e.g. "7:0" or "4:0.2:8"."""
    parts = str(text).split(":")
    try:
        if len(parts) not in (2, 3):
            raise ValueError
        fingers, mu = int(parts[0]), float(parts[1])
        edges = int(parts[2]) if len(parts) == 3 else 8
    except ValueError:
        raise InputError(
            f"a model is FINGERS:MU[:CONE_EDGES], like 7:0 or 4:0.2:8; got {text!r}"
        ) from None
    return ContactModel(fingers, mu, edges)


def parse_seeds(spec):
    """ "0:4" -> [0, 1, 2, 3]; "1,5,9" or a list -> those seeds."""
    if isinstance(spec, (list, tuple)):
        values = list(spec)
    elif isinstance(spec, int):
        values = [spec]
    else:
        text = str(spec)
        try:
            if ":" in text:
                start, stop = (int(x) for x in text.split(":"))
                values = list(range(start, stop))
            else:
                values = [int(x) for x in text.split(",")]
        except ValueError:
            raise InputError(
                f"seeds are START:STOP or a comma-separated list, got {spec!r}"
            ) from None
    if not values or not all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        raise InputError(f"seeds must be a non-empty list of integers, got {spec!r}")
    return values


def sweep_grid(
    objects: list[str],
    models: list[ContactModel | str] | None = None,
    strategies: list[str] | None = None,
    seeds: str | int | list[int] = "0:1",
    restarts: int = 32,
    regions: tuple[float, ...] = (),
    simulate: bool = False,
) -> list[Cell]:
    """The cells of a sweep, in grid order (objects, then models, strategies, seeds).

    Args:
      objects: built-in names or mesh / point-cloud paths.
      models: ContactModels or "FINGERS:MU[:CONE_EDGES]" strings; default ["7:0"].
      strategies: "best" and/or "first"; default ["best"].
      seeds: "START:STOP", "1,5,9", an int or a list of ints.
      restarts: restarts per cell.
      regions: ratios q_min / Q: contact regions of every final grasp at each (table columns
        region_ratios, region_size_mean, region_margin_median, region_margin_min).
      simulate: MuJoCo's verdict on every final grasp (jg.simulate; columns sim_success,
        sim_held).

    Examples:
      >>> import jaxgrasp as jg
      >>> len(jg.sweep_grid(["knight", "box"], ["7:0", "4:0.2:8"], ["best"], "0:2", 8))
      8
    """
    if not objects:
        raise InputError("a sweep needs at least one object")
    models = [x if isinstance(x, ContactModel) else parse_model(x) for x in models or ["7:0"]]
    strategies = list(strategies or ["best"])
    for s in strategies:
        if s not in ("best", "first"):
            raise InputError(f"strategy must be best or first, got {s!r}")
    restarts = check_count(restarts, "restarts")
    ratios = tuple(check_ratio(r) for r in regions)
    grid = itertools.product(objects, models, strategies, parse_seeds(seeds))
    return [
        Cell(
            str(o),
            model.fingers,
            model.mu,
            model.cone_edges,
            s,
            seed,
            restarts,
            ratios,
            bool(simulate),
        )
        for o, model, s, seed in grid
    ]


def read_sweep_config(path: str | os.PathLike) -> list[Cell]:
    """The cells of a TOML sweep file: keys objects, model (a list), strategy, seeds, restarts,
    regions (a list of ratios) and simulate (true or false)."""
    import tomllib

    try:
        with open(path, "rb") as f:
            conf = tomllib.load(f)
    except FileNotFoundError:
        raise InputError(f"no such sweep file: {path}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise InputError(f"{path} is not valid TOML: {err}") from None
    known = {
        "objects",
        "model",
        "models",
        "strategy",
        "strategies",
        "seeds",
        "restarts",
        "regions",
        "simulate",
    }
    unknown = set(conf) - known
    if unknown:
        raise InputError(
            f"unknown keys in {path}: {', '.join(sorted(unknown))} "
            f"(known: {', '.join(sorted(known))})"
        )
    listify = lambda v: v if isinstance(v, list) else str(v).split(",")  # noqa: E731
    return sweep_grid(
        listify(conf.get("objects", [])),
        listify(conf.get("models", conf.get("model", ["7:0"]))),
        listify(conf.get("strategies", conf.get("strategy", ["best"]))),
        conf.get("seeds", "0:1"),
        conf.get("restarts", 32),
        listify(conf.get("regions", [])) if "regions" in conf else (),
        bool(conf.get("simulate", False)),
    )


@functools.lru_cache(maxsize=8)
def _load(source):
    import jaxgrasp as jg

    return jg.load_object(source)


def run_cell(cell: Cell) -> tuple[dict, dict]:
    """Computes one cell. Returns (rows: {column: list}, its result document)."""
    import jaxgrasp as jg

    obj = _load(cell.object)
    model = ContactModel(cell.fingers, cell.mu, cell.cone_edges)
    start = time.perf_counter()
    res = jg.synthesize(
        obj,
        model,
        restarts=cell.restarts,
        seed=cell.seed,
        strategy=cell.strategy,
        regions=cell.regions,
    )
    seconds = (time.perf_counter() - start) / cell.restarts
    doc = res.to_dict()
    if cell.simulate and res.fc.found.any():
        add_simulation(doc, jg.simulate(obj, model, res.opt.grasps[res.fc.found]))
    rows = table_rows(
        doc,
        cell=cell.name,
        object=cell.object,
        strategy=cell.strategy,
        seed=cell.seed,
        seconds=seconds,
    )
    return rows, doc


def _save_cell(out, cell, rows, doc):
    import pyarrow.parquet as pq

    base = os.path.join(out, "cells", cell.name)
    write_json(base + ".json", doc)
    write_atomic(base + ".parquet", lambda tmp: pq.write_table(arrow_table(rows), tmp))  # "done"


def _rebuild_table(out, cells):
    import pyarrow as pa
    import pyarrow.parquet as pq

    parts = [
        pq.read_table(os.path.join(out, "cells", c.name + ".parquet"))
        for c in cells
        if os.path.exists(os.path.join(out, "cells", c.name + ".parquet"))
    ]
    table = pa.concat_tables(parts) if parts else arrow_table({c: [] for c in COLUMNS})
    write_atomic(os.path.join(out, "restarts.parquet"), lambda tmp: pq.write_table(table, tmp))
    return table


def sweep(
    cells: list[Cell],
    out: str | os.PathLike,
    *,
    executor: str = "local",
    scheduler: str | None = None,
    workers: int = 2,
    progress: bool = True,
) -> pyarrow.Table:
    """Runs the cells not yet done in `out`, writes their files and the table.

    Args:
      cells: from grid() or load_config().
      out: the sweep directory.
      executor: "local" (cells one after another in this process, each using every core) or
        "dask" (one task per cell on a dask.distributed cluster: a LocalCluster of `workers`
        processes, or the scheduler at `scheduler`, e.g. "tcp://HOST:8786").
    Returns:
      The pyarrow Table of DIR/restarts.parquet.
    """
    if executor not in EXECUTORS:
        raise InputError(f"executor must be local or dask, got {executor!r}")
    names = [c.name for c in cells]
    if len(set(names)) != len(names):
        raise InputError("the sweep lists the same cell twice")
    os.makedirs(os.path.join(out, "cells"), exist_ok=True)
    for stale in os.listdir(os.path.join(out, "cells")):
        if stale.startswith(".tmp-"):  # left by a killed run: never a result
            os.unlink(os.path.join(out, "cells", stale))
    todo = [c for c in cells if not os.path.exists(os.path.join(out, "cells", c.name + ".parquet"))]
    bar = _Progress(
        len(cells),
        len(cells) - len(todo),
        sum(c.restarts for c in cells),
        sum(c.restarts for c in cells) - sum(c.restarts for c in todo),
        progress,
    )
    try:
        for cell, (rows, doc) in _results(todo, executor, scheduler, workers):
            _save_cell(out, cell, rows, doc)
            _rebuild_table(out, cells)
            bar.update(cell.restarts)
    finally:
        bar.close()
    return _rebuild_table(out, cells)


def _results(todo, executor, scheduler, workers):
    if executor == "local":
        for cell in todo:
            yield cell, run_cell(cell)
        return
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise InputError(
            "--executor dask needs dask.distributed: pip install 'jaxgrasp[dask]'"
        ) from None
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
        )
    try:
        # A scheduler address that answers nothing fails in SCHEDULER_TIMEOUT_S, not dask's 30 s.
        with Client(scheduler or cluster, timeout=SCHEDULER_TIMEOUT_S) as client:
            submit = functools.partial(client.submit, _run_cell_on_one_core, pure=False)
            futures = {submit(cell): cell for cell in todo}
            for future in as_completed(futures):
                yield futures[future], future.result()
    except OSError as err:
        raise InputError(f"cannot reach the dask scheduler {scheduler}: {err}") from None
    finally:
        if cluster is not None:
            cluster.close()


def _run_cell_on_one_core(cell):
    """run_cell in a dask worker: the workers are the parallelism (one thread each), so a cell
    uses one core, with neither a thread pool nor helper processes of its own (the results do
    not depend on it)."""
    from jaxgrasp._src import batching

    batching.WORKERS = 1
    return run_cell(cell)


class _Progress:
    """Cells done, restarts per second and time left (tqdm), or nothing."""

    def __init__(self, cells, done, restarts_total, restarts_done, enabled):
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(
                total=restarts_total,
                initial=restarts_done,
                unit="restart",
                desc="sweep",
                dynamic_ncols=True,
            )
        self.cells, self.done = cells, done
        self._describe()

    def _describe(self):
        if self.bar is not None:
            self.bar.set_postfix_str(f"cells {self.done}/{self.cells}")

    def update(self, restarts):
        self.done += 1
        if self.bar is not None:
            self.bar.update(restarts)
            self._describe()

    def close(self):
        if self.bar is not None:
            self.bar.close()
