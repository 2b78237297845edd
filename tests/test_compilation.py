"""compilation.prefetch: a kernel made on a background thread is the one a later run uses.

The checks count the lowerings (`compilation._lower`, one per executable made) and the thread
that made each, compare results with plain `jax.jit` calls bit for bit, and check that a
failure in the background is the caller's error, not a lost one.
"""

import os
import pickle
import subprocess
import sys
import threading
import time
import weakref

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxgrasp as jg
from jaxgrasp._src import alg1, alg2, compilation


@jax.jit
def _affine(x, y):
    return jnp.sin(x) @ y + 1.0


@pytest.fixture
def fresh(monkeypatch):
    return _fresh(monkeypatch)


def _fresh(monkeypatch):
    """No executable made yet; every lowering recorded as (kernel name, thread name)."""
    monkeypatch.setattr(compilation, "_EXECUTABLES", {})
    monkeypatch.setattr(compilation, "_LOADING", {})
    made, lower = [], compilation._lower

    def recorded(jitted, static, args):
        made.append((getattr(jitted, "__name__", ""), threading.current_thread().name))
        return lower(jitted, static, args)

    monkeypatch.setattr(compilation, "_lower", recorded)
    return made


def _inputs():
    rng = np.random.default_rng(3)
    return jnp.asarray(rng.normal(size=(5, 4))), jnp.asarray(rng.normal(size=(4, 3)))


@jax.enable_x64(True)
def test_a_prefetched_executable_is_the_one_run_uses(fresh):
    x, y = _inputs()
    shapes = [jax.ShapeDtypeStruct(a.shape, a.dtype) for a in (x, y)]
    thread = compilation.prefetch(_affine, *shapes)
    thread.join()
    assert compilation.prefetch(_affine, *shapes) is None  # made already: nothing started
    before = compilation.compile_seconds()
    out = compilation.run(_affine, x, y)
    assert fresh == [("_affine", "jaxgrasp-prefetch")]  # lowered once, in the background
    assert compilation.compile_seconds() == before  # nothing waited for
    assert out.dtype == jnp.float64  # the caller's x64, not the thread's default
    np.testing.assert_array_equal(np.asarray(out), np.asarray(_affine(x, y)))


@jax.enable_x64(True)
def test_a_run_waits_for_the_prefetch_in_progress_and_counts_the_wait_once(fresh, monkeypatch):
    """Two runs arriving while the prefetch is still making the kernel wait for it (one
    lowering in all), and the compile time counts the time they waited once, not twice."""
    x, y = _inputs()
    started, release, lower = threading.Event(), threading.Event(), compilation._lower

    def held(jitted, static, args):
        started.set()
        release.wait(timeout=30)
        return lower(jitted, static, args)

    monkeypatch.setattr(compilation, "_lower", held)
    compilation.prefetch(_affine, x, y)
    assert started.wait(timeout=30)
    outs, before, start = [], compilation.compile_seconds(), time.perf_counter()

    def one():
        with jax.enable_x64(True):
            outs.append(np.asarray(compilation.run(_affine, x, y)))

    runs = [threading.Thread(target=one) for _ in range(2)]
    for t in runs:
        t.start()
    for _ in range(3000):  # both waiting before the kernel is let go (or 30 s: it fails)
        if compilation._WAITING[0] == 2:
            break
        time.sleep(0.01)
    release.set()
    for t in runs:
        t.join()
    elapsed = time.perf_counter() - start
    waited = compilation.compile_seconds() - before
    assert [name for name, _ in fresh] == ["_affine"]
    assert 0 < waited <= elapsed  # two overlapping waits, counted as one
    for out in outs:
        np.testing.assert_array_equal(out, np.asarray(_affine(x, y)))


@jax.enable_x64(True)
def test_a_failed_prefetch_leaves_the_making_and_the_error_to_the_run(fresh, monkeypatch):
    x, y = _inputs()
    lower = compilation._lower

    def fails_in_the_background(jitted, static, args):
        if threading.current_thread().name == "jaxgrasp-prefetch":
            raise RuntimeError("a background failure")
        return lower(jitted, static, args)

    monkeypatch.setattr(compilation, "_lower", fails_in_the_background)
    compilation.prefetch(_affine, x, y).join()
    assert not compilation._LOADING and not compilation._EXECUTABLES
    np.testing.assert_array_equal(
        np.asarray(compilation.run(_affine, x, y)), np.asarray(_affine(x, y))
    )

    def always_fails(jitted, static, args):
        raise RuntimeError("no kernel")

    monkeypatch.setattr(compilation, "_LOADING", {})
    monkeypatch.setattr(compilation, "_EXECUTABLES", {})
    monkeypatch.setattr(compilation, "_lower", always_fails)
    compilation.prefetch(_affine, x, y).join()
    with pytest.raises(RuntimeError, match="no kernel"):
        compilation.run(_affine, x, y)
    assert compilation._WAITING[0] == 0 and not compilation._LOADING


@pytest.mark.parametrize("strategy, blocks_from", [("best", None), ("first", 0)])
def test_synthesize_prefetches_the_kernels_algorithm_2_and_qualities_run(
    knight, strategy, blocks_from, monkeypatch
):
    """The shapes synthesize prefetches for seven fingers are those its runs use, with swap
    blocks (forced on the knight) and without: a wrong guess would load a kernel for nothing."""
    if blocks_from is not None:
        monkeypatch.setattr(alg2, "SWAP_BLOCKS_FROM", blocks_from)
        monkeypatch.setattr(alg2, "_SWAP_BLOCKS", weakref.WeakKeyDictionary())
    prefetched, ran, run = [], [], compilation.run

    def record_prefetch(jitted, *args, static=()):
        prefetched.append(compilation._key(jitted, static, args))

    def record_run(jitted, *args, static=()):
        ran.append(compilation._key(jitted, static, args))
        return run(jitted, *args, static=static)

    monkeypatch.setattr(compilation, "prefetch", record_prefetch)
    monkeypatch.setattr(compilation, "run", record_run)
    jg.synthesize(knight, jg.ContactModel(7), restarts=3, seed=1, strategy=strategy, max_iter_opt=9)
    names = sorted({key[0].__name__ for key in prefetched})  # optimize asks for qualities too
    assert names == ["_simplex_chunk", "_simplex_quality_batch"]
    assert all(key in ran for key in prefetched)


def test_kernels_made_in_the_background_give_the_same_results(knight, monkeypatch):
    """synthesize with its Algorithm 2 and quality kernels made by the prefetch (from shapes
    alone) gives what the same kernels made from the arrays give, bit for bit."""
    model = jg.ContactModel(7)

    def run():
        res = jg.synthesize(knight, model, restarts=3, seed=5, max_iter_opt=6)
        return [res.initial, res.opt.grasps, res.opt.quality, res.opt.history, res.fc.grasps]

    monkeypatch.setattr(compilation, "prefetch", lambda *a, **k: None)
    plain = run()
    monkeypatch.undo()
    made = _fresh(monkeypatch)
    background = run()
    assert ("_simplex_quality_batch", "jaxgrasp-prefetch") in made
    assert [name for name, _ in made].count("_simplex_chunk") == 2  # Algorithm 1's and 2's
    assert sum(thread == "jaxgrasp-prefetch" for _, thread in made) == 2
    for a, b in zip(plain, background):
        np.testing.assert_array_equal(a, b)


_LAPACK_CHECK = """
import sys
import numpy as np, jax, jax.numpy as jnp
from jaxgrasp._src import compilation
compilation.enable_persistent_cache(sys.argv[1])
m = np.array([[4.0, 1, 0, 2], [1, 3, 1, 0], [0, 1, 2, 1], [2, 0, 1, 5]])
with jax.enable_x64(True):
    inverse = np.asarray(compilation.run(jax.jit(jnp.linalg.inv), m))  # LU: a LAPACK call
before = 'scipy.linalg' in sys.modules
import scipy.linalg  # the ordinary import, after jaxlib took its LAPACK
assert np.allclose(inverse, scipy.linalg.inv(m), rtol=1e-13, atol=1e-15)
assert scipy.linalg.cython_blas.__name__ == 'scipy.linalg.cython_blas'
print(before, np.abs(inverse @ m - np.eye(4)).max() < 1e-14)
"""


def test_kernels_get_lapack_without_importing_scipy_linalg(tmp_path):
    """jaxlib takes LAPACK from SciPy's Cython modules, which imported all of scipy.linalg
    (0.14-0.21 s of a command); `_lapack_ready` hands them over alone. A kernel calling LAPACK
    gives NumPy's answer, traced (first process) and loaded from the cache (second), without
    scipy.linalg; importing it afterwards is the ordinary import."""
    for _ in range(2):
        done = subprocess.run(
            [sys.executable, "-c", _LAPACK_CHECK, str(tmp_path)], capture_output=True, text=True
        )
        assert done.returncode == 0, done.stderr
        assert done.stdout.split() == ["False", "True"]
    assert os.listdir(tmp_path / "traced")  # the second process loaded the traced kernel


_INSTALL_CHECK = """
import pickle, sys
import jax, numpy as np
from jaxgrasp._src import alg1, compilation
made, lower = [], compilation._lower
compilation._lower = lambda *args: made.append(1) or lower(*args)
with open(sys.argv[1], "rb") as f:
    compilation.install_kernels(pickle.load(f))
with jax.enable_x64(True):
    keys = np.asarray(alg1.restart_keys(7, 0, 5))
print(len(made), keys.tobytes().hex())
"""


def test_another_process_runs_the_kernels_this_one_compiled(tmp_path, monkeypatch):
    """portable_kernels hands batching's helpers this process's executables: another process
    runs them without compiling (none lowered), to the same bits; what was given is skipped
    the next time, and an entry that does not load is left to be compiled."""
    made = _fresh(monkeypatch)
    monkeypatch.setattr(compilation, "_PORTABLE", {})
    with jax.enable_x64(True):
        keys = np.asarray(alg1.restart_keys(7, 0, 5))
    assert len(made) == 1
    kernels = compilation.portable_kernels()
    assert len(kernels) == 1
    assert compilation.portable_kernels(skip=set(kernels)) == {}
    path = tmp_path / "kernels.pkl"
    for given, lowered in ((list(kernels.values()), "0"), ([], "1")):
        path.write_bytes(pickle.dumps(given))
        done = subprocess.run(
            [sys.executable, "-c", _INSTALL_CHECK, str(path)], capture_output=True, text=True
        )
        assert done.returncode == 0, done.stderr
        assert done.stdout.split() == [lowered, keys.tobytes().hex()]
    name, static, shapes, _ = next(iter(kernels.values()))
    monkeypatch.setattr(compilation, "_EXECUTABLES", {})
    monkeypatch.setattr(compilation, "_GIVEN", {})
    compilation.install_kernels([(name, static, shapes, (b"not an executable", None, None))])
    with jax.enable_x64(True):
        np.testing.assert_array_equal(np.asarray(alg1.restart_keys(7, 0, 5)), keys)
    assert len(made) == 2 and not compilation._GIVEN  # compiled after all
