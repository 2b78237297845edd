"""batching.spread: items on this thread and helper processes give what a plain loop gives.

The helpers import the function by name, so the functions here are module-level.
"""

import os
import select
import signal
import threading
import time
import warnings

import numpy as np
import pytest

import jaxgrasp as jg
from jaxgrasp._src import alg1, batching, compilation


def slow_square(shared, x):
    delay, bad, helpers_from = shared  # fails on item `bad`, and in helpers from item helpers_from
    time.sleep(delay)
    if x == bad or (x >= helpers_from and os.getpid() != PARENT):
        raise ValueError(f"item {x}")
    return os.getpid(), x * x


def where_kept(shared, x):
    """(pid, the persistent cache folder, whether scipy.spatial is imported) where x runs."""
    import sys

    time.sleep(shared)
    return os.getpid(), compilation.persistent_folder(), "scipy.spatial" in sys.modules


def slowed_here_cone_restart(shared, key):
    """Algorithm 1's restart, 50 ms slower in this process than in a helper."""
    if os.getpid() == PARENT:
        time.sleep(0.05)
    return CONE_RESTART(shared, key)


CONE_RESTART = alg1._cone_restart  # before any test patches it


# The helpers import this module anew, with this process's environment: the pid stays ours.
PARENT = int(os.environ.setdefault("JAXGRASP_TEST_SPREAD_PARENT", str(os.getpid())))


def _ready_ahead(shared):
    """Hands the helpers started ahead (batching.helpers_ahead) slow_square's work, which each
    answers once it has imported jaxgrasp, so that they take items from a spread's first: the
    spread hands them the work again, a message they answer at once."""
    for helper in batching._AHEAD:
        helper.start(slow_square, shared)


@pytest.fixture
def two_workers(monkeypatch):
    """Two workers, helpers from the first item, and no helper kept from another test."""
    monkeypatch.setattr(batching, "WORKERS", 2)
    monkeypatch.setattr(batching, "HELPERS_FROM", 1)
    batching.stop_helpers()
    yield
    batching.stop_helpers()


def test_spread_keeps_the_order_and_uses_a_helper(two_workers):
    """60 items of 0.1 s: a helper starts in about 1.5 s and takes some of them; the results come
    in the items' order, each counted once."""
    counted = []
    out = batching.spread(slow_square, (0.1, None, 10**9), range(60), lambda: counted.append(1))
    assert [value for _, value in out] == [x * x for x in range(60)]
    assert len(counted) == 60
    assert {pid for pid, _ in out} - {os.getpid()}  # some ran in a helper


def test_spread_short_run_does_not_wait_for_helpers(two_workers, monkeypatch):
    """Items done before a helper has started: the run returns with the helper still starting
    (never ready), and the helper is killed."""
    launched, launch = [], batching._Helper.launch

    def recorded(self):
        launched.append(self)
        return launch(self)

    monkeypatch.setattr(batching._Helper, "launch", recorded)
    out = batching.spread(slow_square, (0.0, None, 10**9), range(5))
    assert [value for _, value in out] == [0, 1, 4, 9, 16]
    assert {pid for pid, _ in out} == {os.getpid()}
    assert launched and all(helper.ready is False for helper in launched)
    for helper in launched:
        assert helper.process.wait(timeout=10) is not None  # killed


def test_spread_raises_the_items_own_exception(two_workers):
    """An item that fails in a helper is run here, so its exception is raised as it is."""
    with pytest.raises(ValueError, match="item 39"):
        batching.spread(slow_square, (0.05, 39, 10**9), range(40))


def test_spread_runs_here_what_a_helper_fails(two_workers):
    """A helper that fails an item is dropped and the item run here: every item from 20 on,
    which fail only in a helper, comes from this process, and some before came from one. The
    helper is started ahead and made ready before the run (`_ready_ahead`): left to start
    within the run, it once took longer to import jaxgrasp than this process took over the
    first 20 items (3 s), and took none of them."""
    shared = (0.15, None, 20)
    with batching.helpers_ahead(40):
        _ready_ahead(shared)
        out = batching.spread(slow_square, shared, range(40))
    assert [value for _, value in out] == [x * x for x in range(40)]
    assert {pid for pid, _ in out[20:]} == {os.getpid()}
    assert {pid for pid, _ in out[:20]} - {os.getpid()}


def test_frictional_algorithm_1_on_helpers_is_the_threads_results(box, two_workers, monkeypatch):
    """Algorithm 1's cone search on helper processes finds the same bases, completions and
    grasps as the same restarts on threads of this process (each restart depends on its key
    alone)."""
    model = jg.ContactModel(4, mu=0.5, cone_edges=8)
    monkeypatch.setattr(batching, "HELPERS_FROM", 10**9)
    threads = jg.find_fc_grasps(box, model, restarts=64, seed=4)
    monkeypatch.setattr(batching, "HELPERS_FROM", 1)
    # a helper that has started and waits, and restarts slowed here, so that it takes some
    batching.spread(slow_square, (0.1, None, 10**9), range(60))
    assert batching._IDLE
    monkeypatch.setattr(alg1, "_cone_restart", slowed_here_cone_restart)
    calls, call = [], batching._Helper.call
    monkeypatch.setattr(batching._Helper, "call", lambda self, x: calls.append(1) or call(self, x))
    helpers = jg.find_fc_grasps(box, model, restarts=64, seed=4)
    assert calls  # some restarts ran in a helper
    assert threads.found.all()
    for name in ("found", "grasps", "bases", "iterations", "status"):
        assert np.array_equal(getattr(threads, name), getattr(helpers, name)), name
    assert all(np.array_equal(a, b) for a, b in zip(threads.completions, helpers.completions))


def test_frictional_restarts_on_helpers_are_the_threads_results(box, monkeypatch):
    """Algorithm 2 on helper processes takes the same swaps to the same qualities, bit for bit,
    as on threads of this process."""
    model = jg.ContactModel(4, mu=0.5, cone_edges=8)
    start = jg.find_fc_grasps(box, model, restarts=24, seed=2).grasps
    monkeypatch.setattr(batching, "WORKERS", 2)
    monkeypatch.setattr(batching, "HELPERS_FROM", 10**9)
    threads = jg.optimize(box, model, start, strategy="first", max_iter=6)
    monkeypatch.setattr(batching, "HELPERS_FROM", 1)
    calls, call = [], batching._Helper.call
    monkeypatch.setattr(batching._Helper, "call", lambda self, x: calls.append(1) or call(self, x))
    # the helper is started and ready before the run: the box's 24 short restarts can all end
    # here before a helper started inside the run has imported jaxgrasp (CI failed so once)
    with batching.helpers_ahead(len(start)):
        _ready_ahead((0.05, None, 10**9))
        helpers = jg.optimize(box, model, start, strategy="first", max_iter=6)
    assert calls  # some restarts ran in a helper
    assert np.array_equal(threads.grasps, helpers.grasps)
    np.testing.assert_array_equal(threads.history, helpers.history)
    assert np.all(threads.iterations > 0)


def test_helpers_started_ahead_are_taken_or_killed(two_workers):
    """helpers_ahead starts the helpers before the work they are for: a spread inside the block
    takes them (they are up sooner), and one never taken is killed when the block ends."""
    with batching.helpers_ahead(40):
        ahead = list(batching._AHEAD)
        _ready_ahead((0.05, None, 10**9))  # they have imported jaxgrasp: up from the first item
        out = batching.spread(slow_square, (0.05, None, 10**9), range(40))
        assert not batching._AHEAD  # taken
    assert [value for _, value in out] == [x * x for x in range(40)]
    assert {pid for pid, _ in out} - {os.getpid()}  # a helper ready from the start took some
    assert len(ahead) == 2 and set(batching._IDLE) == set(ahead)  # they worked: they wait
    batching.stop_helpers()
    with batching.helpers_ahead(40):
        unused = list(batching._AHEAD)
    assert ahead and unused and not batching._AHEAD
    for helper in ahead + unused:
        assert helper.process.wait(timeout=10) is not None  # killed, none left running


@pytest.mark.parametrize("cache", [False, True])
def test_helpers_use_the_parents_persistent_cache(two_workers, tmp_path, monkeypatch, cache):
    """A helper loads kernels from the cache folder the parent uses (its first restart compiled
    them for 0.44 s without it), or none when the parent has none; and has Qhull imported
    before its first item."""
    folder = str(tmp_path) if cache else None
    traced = str(tmp_path / "traced") if cache else None
    monkeypatch.setattr(compilation, "_TRACED_FOLDER", [traced])
    out = batching.spread(where_kept, 0.1, range(60))
    in_helpers = {(folder_, spatial) for pid, folder_, spatial in out if pid != os.getpid()}
    assert in_helpers == {(folder, True)}


def test_helpers_wait_for_the_next_spread_and_leave_when_idle(two_workers, monkeypatch):
    """Helpers that worked take the next spread's items at once, all of them (the same
    processes, no new launch, the new shared values; this thread takes none while they do);
    once idle longer than HELPER_IDLE_S they exit by themselves, and the next spread starts new
    ones. helpers_ahead starts none while they wait."""
    monkeypatch.setattr(batching, "HELPER_IDLE_S", 3.0)
    with batching.helpers_ahead(40):
        _ready_ahead((0.05, None, 10**9))
        batching.spread(slow_square, (0.05, None, 10**9), range(40))
    kept = list(batching._IDLE)
    assert len(kept) == 2  # one a worker
    launched, launch = [], batching._Helper.launch
    monkeypatch.setattr(
        batching._Helper, "launch", lambda self: launched.append(self) or launch(self)
    )
    with batching.helpers_ahead(40):
        assert not batching._AHEAD
        second = batching.spread(slow_square, (0.01, 7, 10**9), [x for x in range(40) if x != 7])
    assert [v for _, v in second] == [x * x for x in range(40) if x != 7]
    assert {pid for pid, _ in second} <= {helper.process.pid for helper in kept}
    assert not launched and set(batching._IDLE) == set(kept)
    for helper in kept:
        assert helper.process.wait(timeout=30) == 0  # left by itself after 3 s at rest
    third = batching.spread(slow_square, (0.05, None, 10**9), range(40))
    assert [v for _, v in third] == [x * x for x in range(40)] and len(launched) == 2


def where_held(shared, x):
    """(pid, the cores where x runs)."""
    time.sleep(shared)
    return os.getpid(), tuple(sorted(os.sched_getaffinity(0)))


@pytest.mark.skipif(
    not hasattr(os, "sched_setaffinity") or len(batching.CORES or []) < 2,
    reason="holds a process to a core: Linux, two cores",
)
def test_each_helper_is_held_to_a_core_of_its_own(two_workers):
    """A helper per worker, each on one core and no two on the same one; this process's cores
    stay as they were."""
    before = os.sched_getaffinity(0)
    with batching.helpers_ahead(40):
        _ready_ahead((0.05, None, 10**9))
        out = batching.spread(where_held, 0.05, range(40))
    held = {pid: cores for pid, cores in out if pid != os.getpid()}
    assert len(held) == 2 and all(len(cores) == 1 for cores in held.values())
    assert len(set(held.values())) == 2 and set(held.values()) <= {(c,) for c in batching.CORES}
    assert os.sched_getaffinity(0) == before


def test_no_helper_is_kept_after_an_error(two_workers):
    """An item's exception ends the run with its helpers killed, none kept."""
    with pytest.raises(ValueError, match="item 3"):
        batching.spread(slow_square, (0.05, 3, 10**9), range(40))
    assert not batching._IDLE


def test_a_kept_helper_serves_only_runs_with_its_cache(two_workers, tmp_path, monkeypatch):
    """A helper keeps the persistent cache it was first given: a run with another cache (here:
    one turned on after it) gets new helpers, with that cache, and the old ones are ended."""
    batching.spread(where_kept, 0.1, range(60))  # the helpers start in about 2 s
    old = list(batching._IDLE)
    assert old
    monkeypatch.setattr(compilation, "_TRACED_FOLDER", [str(tmp_path / "traced")])
    out = batching.spread(where_kept, 0.1, range(60))
    in_helpers = {(pid, folder) for pid, folder, _ in out if pid != os.getpid()}
    old_pids = {helper.process.pid for helper in old}
    assert in_helpers and all(f == str(tmp_path) and p not in old_pids for p, f in in_helpers)
    for helper in old:
        assert helper.process.wait(timeout=10) is not None


def _square_where(x):
    """(the thread it ran on, x squared), a little slowly, so that both workers take items."""
    time.sleep(0.01)
    return threading.current_thread(), x * x


def _finishes(call):
    """call() on a daemon thread, joined for up to a minute: a thread_map that waits on work that
    nothing runs fails the test instead of hanging it. Returns call's result."""
    out = []
    thread = threading.Thread(target=lambda: out.append(call()), daemon=True)
    thread.start()
    thread.join(60)
    assert not thread.is_alive(), "thread_map is waiting on items that nothing runs"
    return out[0]


def test_thread_map_keeps_the_order_on_the_same_threads_each_call(monkeypatch):
    """The items come back in order, run on at most WORKERS threads other than this one, and a
    second call runs on the same threads (new threads for each call had left the memory of
    their malloc arenas resident, call after call)."""
    monkeypatch.setattr(batching, "WORKERS", 2)
    first = batching.thread_map(_square_where, range(8))
    second = batching.thread_map(_square_where, range(8))
    assert [v for _, v in first] == [v for _, v in second] == [x * x for x in range(8)]
    threads = {id(t): t for t, _ in first}
    assert 1 <= len(threads) <= 2 and threading.current_thread() not in threads.values()
    assert all(any(t is kept for kept in threads.values()) for t, _ in second)


def test_thread_map_inside_an_item_runs_on_the_items_thread(monkeypatch):
    """A thread_map called from one of thread_map's items runs there, in order: on the pool it
    would wait for threads that are all waiting for it."""
    monkeypatch.setattr(batching, "WORKERS", 2)

    def outer(x):
        return threading.current_thread(), batching.thread_map(_square_where, range(x, x + 3))

    out = _finishes(lambda: batching.thread_map(outer, range(4)))
    for x, (thread, inner) in enumerate(out):
        assert [v for _, v in inner] == [y * y for y in range(x, x + 3)]
        assert all(t is thread for t, _ in inner)


def test_thread_map_in_a_forked_child_runs_on_threads_of_its_own(monkeypatch):
    """A child made by fork() inherits the pool but not its threads: its thread_map starts its
    own instead of queueing items that nothing takes."""
    monkeypatch.setattr(batching, "WORKERS", 2)
    batching.thread_map(_square_where, range(4))  # this process's pool has threads
    read, write = os.pipe()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # JAX's warning that fork() and threads mix badly
        pid = os.fork()
    if pid == 0:  # the child: the squares, or nothing if it hangs
        try:
            values = [v for _, v in batching.thread_map(_square_where, range(6))]
            os.write(write, repr(values).encode())
        finally:
            os._exit(0)
    os.close(write)
    try:
        ready, _, _ = select.select([read], [], [], 60)
        got = os.read(read, 1000).decode() if ready else None
    finally:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        os.close(read)
    assert got == repr([x * x for x in range(6)])
