"""The JAX side: float64 everywhere, and compilation timed apart from running.

jaxgrasp turns on float64 only inside its own calls (jax.enable_x64), so importing it does not
change a user's other JAX code. Every kernel is compiled ahead of time once per shape; the cache
makes a new seed, object of the same size or batch of the same size reuse the executable.
"""

from __future__ import annotations

import concurrent.futures
import functools
import os
import threading
import time

import jax
import numpy as np
import threadpoolctl

_EXECUTABLES = {}
_COMPILE_LOCK = threading.Lock()
COMPILE_SECONDS = [0.0]  # total spent compiling, read by the driver to report compile time apart


def enable_persistent_cache(path=None):
    """Keeps compiled kernels on disk, so a second identical run compiles nothing.

    The command turns it on (in $JAXGRASP_CACHE, else $XDG_CACHE_HOME/jaxgrasp, else
    ~/.cache/jaxgrasp); a library user may call it, since it changes JAX's global settings.
    """
    if path is None:
        path = os.environ.get("JAXGRASP_CACHE") or os.path.join(
            os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "jaxgrasp")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return None  # a read-only home: run without the cache
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path


def bucket(n):
    """The next power of two >= n: batches of similar size share one compiled kernel."""
    return 1 << max(0, int(np.ceil(np.log2(max(n, 1)))))


POINT_ALIGN = 128  # XLA's loops over points run 3-5x slower over an odd number of them (330,001
                  # points: 44 ns a point, against 9 ns at 330,112)


def pad_points(wrenches_t):
    """(6, N) wrenches padded with zero columns to a multiple of POINT_ALIGN. The kernels that
    take them keep the padding out of every result (a zero wrench is never a candidate)."""
    return np.pad(wrenches_t, ((0, 0), (0, -wrenches_t.shape[1] % POINT_ALIGN)))


def x64(fn):
    """Runs fn with jax_enable_x64 on."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with jax.enable_x64(True):
            return fn(*args, **kwargs)

    return wrapper


def run(jitted, *args, static=()):
    """Calls a jax.jit-ted function through a cached ahead-of-time executable.

    Args:
      jitted: a jax.jit-wrapped function whose static arguments come first, as `static`.
      args: array arguments; their shapes and dtypes key the cache.
    """
    key = (jitted, static, tuple((getattr(a, "shape", ()), str(getattr(a, "dtype", type(a))))
                                 for a in jax.tree_util.tree_leaves(args)))
    executable = _EXECUTABLES.get(key)
    if executable is None:
        with _COMPILE_LOCK:  # two threads meeting a new shape at once compile it once
            executable = _EXECUTABLES.get(key)
            if executable is None:
                start = time.perf_counter()
                executable = jitted.lower(*static, *args).compile()
                COMPILE_SECONDS[0] += time.perf_counter() - start
                _EXECUTABLES[key] = executable
    return executable(*args)


# Restarts go to the kernels in chunks of this many, padded with inactive rows, so one compiled
# shape serves every batch size; chunks run on a thread pool, one thread per core (JAX releases
# the GIL while an executable runs, so the cores really work in parallel).
CHUNK = 16
WORKERS = max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)


def map_chunks(kernel, rows):
    """Runs kernel(rows_chunk (CHUNK, ...), active (CHUNK,) bool) over rows (R, ...) in chunks.

    The chunks are as even as they can be, and as many as a multiple of the workers, so that
    no thread is left idle at the end (20 restarts: two chunks of 10, not 16 and 4).

    Returns the kernel's outputs (a pytree of arrays with a leading CHUNK axis) concatenated
    over chunks and cut to R, as NumPy arrays.
    """
    rows = np.asarray(rows)
    per_round = CHUNK * WORKERS
    parts = np.array_split(np.arange(len(rows)), WORKERS * -(-len(rows) // per_round))

    def one(index):
        part = rows[index]
        padded = np.concatenate([part, np.repeat(part[:1], CHUNK - len(part), axis=0)])
        active = np.arange(CHUNK) < len(part)
        out = kernel(jax.numpy.asarray(padded), jax.numpy.asarray(active))
        return jax.tree_util.tree_map(lambda x: np.asarray(x)[:len(part)], out)

    outs = thread_map(one, [p for p in parts if len(p)])
    return jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *outs)


def thread_map(fn, items):
    """[fn(x) for x in items] on one thread per core, in order (JAX and, for much of its work,
    Qhull release the GIL). The x64 flag is per thread, so each enables it; `run` compiles a new
    shape once even when two threads meet it together.

    While the pool runs, BLAS (NumPy's OpenBLAS) is held to one thread: it otherwise starts a
    thread per core inside each of our threads, and two threads of the frictional Algorithm 2
    then ran slower than one (W2: 1.1x the one-thread speed with BLAS threads, 1.55x without)."""
    items = list(items)

    def one(x):
        with jax.enable_x64(True):
            return fn(x)

    if WORKERS == 1 or len(items) < 2:
        return [one(x) for x in items]
    with threadpoolctl.threadpool_limits(limits=1, user_api="blas"), \
            concurrent.futures.ThreadPoolExecutor(WORKERS) as pool:
        return list(pool.map(one, items))


def check_count(value, name, minimum=1):
    """An integer >= minimum from the user, or an InputError."""
    from jaxgrasp.errors import InputError

    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InputError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)
