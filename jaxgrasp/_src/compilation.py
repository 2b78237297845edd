"""Compilation: float64 inside our calls, kernels compiled once per shape and timed apart.

jaxgrasp turns on float64 only inside its own calls (jax.enable_x64), so importing it does not
change a user's other JAX code. Every kernel is compiled ahead of time once per shape; the cache
makes a new seed, object of the same size or batch of the same size reuse the executable.
"""

from __future__ import annotations

import functools
import os
import threading
import time

import jax

_EXECUTABLES = {}
_COMPILE_LOCK = threading.Lock()
_COMPILE_SECONDS = [0.0]  # total spent compiling, read by the driver to report compile time apart


def compile_seconds() -> float:
    """Seconds this process has spent compiling kernels so far."""
    return _COMPILE_SECONDS[0]


def cache_folder() -> str:
    """jaxgrasp's cache folder: $JAXGRASP_CACHE, else $XDG_CACHE_HOME/jaxgrasp, else
    ~/.cache/jaxgrasp (compiled kernels, and the convex pieces of simulated meshes)."""
    return os.environ.get("JAXGRASP_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "jaxgrasp"
    )


def enable_persistent_cache(path: str | os.PathLike | None = None) -> str | None:
    """Keeps compiled kernels on disk, so a second identical run compiles nothing.

    The command turns it on. A library user may call it too; it changes JAX's global settings.

    Args:
      path: the cache folder; default $JAXGRASP_CACHE, else $XDG_CACHE_HOME/jaxgrasp, else
        ~/.cache/jaxgrasp.
    Returns:
      The folder used, or None when it cannot be created (the run goes on without a cache).

    Examples:
      >>> import jaxgrasp as jg
      >>> folder = jg.enable_persistent_cache()
    """
    path = os.fspath(cache_folder() if path is None else path)
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return None  # a read-only home: run without the cache
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path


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
    leaves = jax.tree_util.tree_leaves(args)
    key = (
        jitted,
        static,
        tuple((getattr(a, "shape", ()), str(getattr(a, "dtype", type(a)))) for a in leaves),
    )
    executable = _EXECUTABLES.get(key)
    if executable is None:
        with _COMPILE_LOCK:  # two threads meeting a new shape at once compile it once
            executable = _EXECUTABLES.get(key)
            if executable is None:
                start = time.perf_counter()
                executable = jitted.lower(*static, *args).compile()
                _COMPILE_SECONDS[0] += time.perf_counter() - start
                _EXECUTABLES[key] = executable
    return executable(*args)
