"""Batching: restarts in chunks of one compiled shape, chunks and host loops on every core."""

from __future__ import annotations

import collections
import concurrent.futures
import contextlib
import os
import pickle
import subprocess
import sys
import threading

import jax
import numpy as np
import threadpoolctl

from jaxgrasp._src import compilation, progress
from jaxgrasp._src.sizes import RESTART_CHUNK

# The cores this process may run on, where the system says (Linux); None elsewhere.
CORES = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None

# One thread per core: JAX releases the GIL while an executable runs, and so does Qhull for
# much of its work, so the cores really work in parallel.
WORKERS = max(1, len(CORES) if CORES else os.cpu_count() or 1)


# spread() runs its items on helper processes beside this one from this many items on (fewer
# take too short a time to pay a helper's start, about 1.5 s: importing jaxgrasp).
HELPERS_FROM = 32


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
    then ran barely faster than one. A thread_map inside an item runs on its item's thread:
    the cores are taken already (and the pool's threads, which it would wait for)."""
    items = list(items)

    def one(x):
        _ON_POOL.active = True
        try:
            with jax.enable_x64(True):
                return fn(x)
        finally:
            _ON_POOL.active = False

    if WORKERS == 1 or len(items) < 2 or getattr(_ON_POOL, "active", False):
        with jax.enable_x64(True):
            return [fn(x) for x in items]
    with threadpoolctl.threadpool_limits(limits=1, user_api="blas"):
        futures = [_pool().submit(one, x) for x in items]
        try:
            return [future.result() for future in futures]
        except BaseException:
            # an item failed, or Ctrl-C: drop the items not started rather than wait for them
            for future in futures:
                future.cancel()
            raise


def _pool():
    """The worker threads, started once per process (and per WORKERS, which tests change).

    A pool of new threads for each call had left memory resident that no later call reused:
    glibc's malloc gives threads arenas of their own, and the freed memory of those that ended
    stayed with theirs. Ten calls of W9's Algorithm 1 (330k points) in one process left
    38 MiB to 174 MiB resident over the loaded object, settled (malloc_trim), against
    48 MiB to 83 MiB on these threads (bench.py's W9 after ten calls: 163 against 66-72). A
    child made by fork() gets no threads: it starts its own pool (the parent's would take work
    that nothing runs)."""
    key = (os.getpid(), WORKERS)
    with _POOL_LOCK:
        if _POOL.get("key") != key:
            if _POOL.get("key", (None,))[0] == key[0]:  # WORKERS changed: end the old threads
                _POOL["pool"].shutdown(wait=False)
            _POOL.update(
                key=key,
                pool=concurrent.futures.ThreadPoolExecutor(WORKERS, "jaxgrasp-worker"),
            )
        return _POOL["pool"]


_POOL = {}
_POOL_LOCK = threading.Lock()
_ON_POOL = threading.local()  # .active: this thread is running one of thread_map's items


def spread(fn, shared, items, done=lambda: None):
    """[fn(shared, x) for x in items], on WORKERS helper processes, each held to a core of its
    own, and on this thread while none of them is taking items (until the first is ready).

    For host loops that hold the GIL most of the time (frictional Algorithms 1 and 2: many small
    NumPy calls, so that two threads ran W5's Algorithm 2 only 1.14 times faster than one). fn
    must be a module-level function (a helper imports it) that enables x64 itself where it
    needs it; shared is pickled once per helper. Each item goes to whichever is free, and a
    helper takes items only once it has started, so a run that ends first is done here alone
    (the helpers still starting are killed). Fewer than HELPERS_FROM items, or one worker:
    thread_map. An item a helper fails is run here, so that its exception is raised as it is.
    done() is called as each item finishes.

    Why a helper per core, each held to it, rather than this thread and one helper fewer: XLA
    sizes its thread pool by the cores a process may use when its first kernel runs, and splits
    a kernel's work over them. On the small kernels of these loops, and with two processes
    sharing two cores, that costs more than it gains: W2's Algorithm 2 (100 restarts, warm
    helpers) took 1.51-1.79 s as this thread and one helper, 1.12-1.14 s on two helpers held
    to a core each. A process held to a core only after its first kernel keeps the larger pool,
    and was slower than not held at all (2.73-2.77 s against 2.48 for the 100 restarts on one
    process). This process is never held: it is the caller's.

    The helpers that worked wait for the next spread() of this process (`_IDLE`), which then
    starts at full speed: a new helper spends 1.5-2 s importing jaxgrasp and Qhull and making
    its kernels before its first item, in every call of a sweep. An idle helper drops the run's
    arrays, and exits after HELPER_IDLE_S without work, or when this process ends.
    """
    items = list(items)
    if WORKERS == 1 or len(items) < HELPERS_FROM:
        return thread_map(lambda x: (fn(shared, x), done())[0], items)
    results, todo = [None] * len(items), collections.deque(range(len(items)))
    lock = threading.Condition()  # notified when todo empties or a helper stops taking items
    serving = set()  # the helpers taking items now
    with _LOCK:  # those waiting since an earlier run first, then those started ahead
        waiting = [h for h in _IDLE if h.reusable()][:WORKERS]
        for helper in set(_IDLE) - set(waiting):
            helper.kill()
        _IDLE.clear()
        helpers = waiting + [_AHEAD.pop() for _ in range(min(len(_AHEAD), WORKERS - len(waiting)))]
    helpers += _new_helpers(WORKERS - len(helpers), helpers)
    for helper in helpers:
        helper.ready = None
    # A waiting helper is ready within milliseconds: this thread waits for those before it takes
    # an item (which could otherwise be the one left running here at the end, or compile a
    # kernel the helpers have).
    answered = {helper: threading.Event() for helper in waiting}

    def take(helper=None):  # the next item, or None: for a helper once it is ready, for this
        # thread while none is taking items (they hold every core)
        with lock:
            if helper is None and serving:
                return None
            if todo and (helper is None or helper.ready is True):
                i = todo.popleft()
                if not todo:
                    lock.notify_all()
                return i
            return None

    def feed(helper):
        current = None
        try:
            helper.start(fn, shared)
            with lock:
                if helper.ready is not None:  # no longer wanted
                    return
                helper.ready = True
                serving.add(helper)
            if helper in answered:
                answered[helper].set()
            while (current := take(helper)) is not None:
                status, value = helper.call(items[current])
                if status != "ok":
                    raise RuntimeError(value)
                results[current] = value
                done()
        except Exception:  # died, killed or failed: its item, if any, is run here
            with lock:
                if current is not None and results[current] is None:
                    todo.appendleft(current)
                helper.ready = False  # not kept either
            helper.kill()
        finally:
            if helper in answered:
                answered[helper].set()
            with lock:
                serving.discard(helper)
                lock.notify_all()

    threads = [threading.Thread(target=feed, args=(h,), daemon=True) for h in helpers]
    try:
        for thread in threads:
            thread.start()
        for helper in waiting:
            answered[helper].wait()
        with threadpoolctl.threadpool_limits(limits=1, user_api="blas"):
            while True:
                while (i := take()) is not None:
                    results[i] = fn(shared, items[i])
                    done()
                with lock:  # until nothing is left to take, or no helper is ready to take it
                    lock.wait_for(lambda: not todo or not serving)
                    if todo:
                        continue
                    for helper in helpers:  # the helpers not yet started are not needed
                        if helper.ready is None:
                            helper.ready = False
                            helper.kill()
                for thread in threads:
                    thread.join()
                if not todo:  # (a helper that failed left its item here)
                    break
    except BaseException:  # Ctrl-C or an item's error: no helper is kept
        for helper in helpers:
            helper.kill()
        raise
    kept = [helper for helper in helpers if helper.ready is True and helper.rest()]
    for helper in set(helpers) - set(kept):
        helper.kill()
    with _LOCK:
        _IDLE.extend(kept)
    return results


_LOCK = threading.Lock()
_AHEAD = []  # helpers started by helpers_ahead, not yet taken by a spread()
_IDLE = []  # helpers that worked in an earlier spread(), waiting for the next

# An idle helper exits after this long without work (as loky's workers do after 300 s), so that
# a notebook's kernel does not keep one for its whole life.
HELPER_IDLE_S = 300.0


def stop_helpers():
    """Ends the helper processes waiting for work (they end by themselves when this process
    does, or after HELPER_IDLE_S)."""
    with _LOCK:
        idle = list(_IDLE)
        _IDLE.clear()
    for helper in idle:
        helper.kill()


@contextlib.contextmanager
def helpers_ahead(items):
    """Starts the helper processes of a spread() of `items` items to come in this block, so
    that they import jaxgrasp (about 1.5 s) while the block's work begins (frictional Algorithm
    1 runs here alone until they are up, then with them); those no spread() has taken are killed
    when the block ends."""
    with _LOCK:
        waiting = [helper for helper in _IDLE if helper.reusable()]
    if WORKERS == 1 or items < HELPERS_FROM or len(waiting) >= WORKERS:
        yield
        return
    started = [helper.launch() for helper in _new_helpers(WORKERS - len(waiting), waiting)]
    with _LOCK:
        _AHEAD.extend(started)
    try:
        yield
    finally:
        with _LOCK:
            for helper in started:
                if helper in _AHEAD:
                    _AHEAD.remove(helper)
                    helper.kill()


def _new_helpers(count, others):
    """`count` new _Helpers, each held to a core that none of `others` (helpers) holds while
    there are such cores (then to none)."""
    taken = {helper.core for helper in others}
    free = [core for core in CORES or [] if core not in taken]
    return [_Helper(free[i] if i < len(free) else None) for i in range(count)]


class _Helper:
    """A `python -m jaxgrasp._src.helper` process, held to `core` (None: not held). ready: None
    while starting, True once it works, False once it is no longer wanted."""

    def __init__(self, core=None):
        self.ready, self.process, self.cache, self.core = None, None, None, core
        self.given = set()  # the keys of the kernels handed to it

    def launch(self):
        """Starts the process, which imports jaxgrasp at once, and returns self."""
        # the same modules as here (PYTHONPATH from sys.path; -P: not the working directory's
        # first), and a session of its own, so that a Ctrl-C at the terminal reaches only this
        # process, which kills it
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
        self.process = subprocess.Popen(
            [sys.executable, "-P", "-m", "jaxgrasp._src.helper", str(HELPER_IDLE_S)]
            + ([] if self.core is None else [str(self.core)]),
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=env,
            start_new_session=True,
        )
        return self

    def start(self, fn, shared):
        """Hands the process fn and shared, and waits until it is ready."""
        if self.process is None:
            self.launch()
        self.cache = compilation.persistent_folder()
        kernels = compilation.portable_kernels(skip=self.given)  # this process's, to load
        self.given |= set(kernels)
        self._send(("work", fn, shared, self.cache, list(kernels.values())))
        if pickle.load(self.process.stdout)[0] != "ready":
            raise RuntimeError("the helper did not start")

    def call(self, item):
        self._send(("item", item))
        return pickle.load(self.process.stdout)

    def rest(self):
        """Tells the helper to drop the run's arrays and wait; False if it has gone."""
        try:
            self._send(("rest",))
        except OSError:
            return False
        return self.alive()

    def alive(self):
        return self.process is not None and self.process.poll() is None

    def reusable(self):
        """Alive, and with the persistent cache this process has now (a helper keeps the one it
        was first given)."""
        return self.alive() and self.cache == compilation.persistent_folder()

    def _send(self, message):
        pickle.dump(message, self.process.stdin, protocol=pickle.HIGHEST_PROTOCOL)
        self.process.stdin.flush()

    def kill(self):
        if self.process is not None and self.process.poll() is None:
            self.process.kill()
