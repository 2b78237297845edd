"""Batching: restarts in chunks of one compiled shape, chunks and host loops on every core."""

from __future__ import annotations

import concurrent.futures
import os

import jax
import numpy as np
import threadpoolctl

from jaxgrasp._src import progress
from jaxgrasp._src.sizes import RESTART_CHUNK

# One thread per core: JAX releases the GIL while an executable runs, and so does Qhull for
# much of its work, so the cores really work in parallel.
WORKERS = max(
    1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
)


def map_chunks(kernel, rows):
    """Runs kernel(rows_chunk (RESTART_CHUNK, ...), active (RESTART_CHUNK,) bool) over rows
    (R, ...) in chunks padded with inactive rows.

    The chunks are as even as they can be, and as many as a multiple of the workers, so that
    no thread is left idle at the end (20 restarts: two chunks of 10, not 16 and 4).

    Returns the kernel's outputs (a pytree of arrays with a leading RESTART_CHUNK axis)
    concatenated over chunks and cut to R, as NumPy arrays.
    """
    rows = np.asarray(rows)
    per_round = RESTART_CHUNK * WORKERS
    parts = np.array_split(np.arange(len(rows)), WORKERS * -(-len(rows) // per_round))

    def one(index):
        part = rows[index]
        padded = np.concatenate([part, np.repeat(part[:1], RESTART_CHUNK - len(part), axis=0)])
        active = np.arange(RESTART_CHUNK) < len(part)
        out = kernel(jax.numpy.asarray(padded), jax.numpy.asarray(active))
        out = jax.tree_util.tree_map(lambda x: np.asarray(x)[: len(part)], out)
        progress.report(len(part))
        return out

    outs = thread_map(one, [p for p in parts if len(p)])
    return jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *outs)


def thread_map(fn, items):
    """[fn(x) for x in items] on one thread per core, in order. The x64 flag is per thread, so
    each enables it; compilation.run compiles a new shape once even when two threads meet it.

    While the pool runs, BLAS (NumPy's OpenBLAS) is held to one thread: it otherwise starts a
    thread per core inside each of our threads, and two threads of the frictional Algorithm 2
    then ran barely faster than one."""
    items = list(items)

    def one(x):
        with jax.enable_x64(True):
            return fn(x)

    if WORKERS == 1 or len(items) < 2:
        return [one(x) for x in items]
    with threadpoolctl.threadpool_limits(limits=1, user_api="blas"):
        pool = concurrent.futures.ThreadPoolExecutor(WORKERS)
        try:
            results = list(pool.map(one, items))
        except BaseException:
            # Ctrl-C: drop the items not started rather than wait for all of them.
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown(wait=True)
        return results
