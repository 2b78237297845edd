"""The JAX side: float64 everywhere, and compilation timed apart from running.

jaxgrasp turns on float64 only inside its own calls (jax.enable_x64), so importing it does not
change a user's other JAX code. Every kernel is compiled ahead of time once per shape; the cache
makes a new seed, object of the same size or batch of the same size reuse the executable.
"""

from __future__ import annotations

import functools
import time

import jax

_EXECUTABLES = {}
COMPILE_SECONDS = [0.0]  # total spent compiling, read by the driver to report compile time apart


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
        start = time.perf_counter()
        executable = jitted.lower(*static, *args).compile()
        COMPILE_SECONDS[0] += time.perf_counter() - start
        _EXECUTABLES[key] = executable
    return executable(*args)
