"""A helper process of batching.spread: runs fn(shared, item) on the items its parent sends.

    python -m jaxgrasp._src.helper IDLE_SECONDS [CORE]

Started by the parent with pipes on stdin and stdout, in a session of its own (a Ctrl-C at the
terminal reaches the parent, which kills it). Messages are pickles: ("work", fn, shared, cache,
kernels), fn a module-level function, cache the parent's persistent cache folder (or None) and
kernels the parent's compiled kernels that this helper does not hold yet
(compilation.portable_kernels), answered by ("ready", None); then ("item", x), answered by
("ok", fn(shared, x)) or ("error", message); ("rest",) drops fn and shared until the next work.
It stops at the end of its input (the parent has ended) or after IDLE_SECONDS at rest. With
CORE, every thread of the process is held to that core before its first kernel, so that XLA
makes a thread pool of one (batching.spread says why).
"""

from __future__ import annotations

import os
import pickle
import sys
import threading
import time


def main() -> None:
    # The protocol keeps the real stdout; anything the library prints goes to stderr instead.
    protocol_out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    protocol_in = sys.stdin.buffer
    idle_seconds = float(sys.argv[1]) if len(sys.argv) > 1 else float("inf")
    if len(sys.argv) > 2:
        _hold_to_core(int(sys.argv[2]))
    # At once, as the parent may start this ahead of its work: jaxgrasp, and the Qhull of the
    # hull path, the work helpers do (frictional Algorithms 1 and 2; importing scipy.spatial made
    # the first restart 0.3-0.5 s longer).
    import scipy.spatial  # noqa: F401
    import threadpoolctl

    import jaxgrasp  # noqa: F401
    from jaxgrasp._src import compilation

    threadpoolctl.threadpool_limits(limits=1, user_api="blas")  # one core: the parent has the rest

    def send(message):
        pickle.dump(message, protocol_out, protocol=pickle.HIGHEST_PROTOCOL)
        protocol_out.flush()

    resting_since = [time.monotonic()]  # None while there is work
    _leave_when_idle(resting_since, idle_seconds)
    fn = shared = None
    while True:
        try:
            message = pickle.load(protocol_in)  # work: imports fn's module
        except EOFError:
            return
        if message[0] == "work":
            _, fn, shared, cache, kernels = message
            resting_since[0] = None
            if cache is not None and compilation.persistent_folder() is None:
                # the parent's kernels load, not compile (the parent gives a kept helper work
                # only while its cache is the same)
                compilation.enable_persistent_cache(cache)
            compilation.install_kernels(kernels)
            send(("ready", None))
        elif message[0] == "rest":
            fn = shared = None
            resting_since[0] = time.monotonic()
        else:
            try:
                send(("ok", fn(shared, message[1])))
            except Exception as error:  # the parent raises it
                send(("error", f"{type(error).__name__}: {error}"))


def _hold_to_core(core):
    """Holds this process's threads, and so those it starts, to one core (where the system
    allows it: Linux; elsewhere, or for a core it refuses, nothing changes)."""
    try:
        threads = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        threads = [0]  # (0: the calling thread)
    for thread in threads:
        try:
            os.sched_setaffinity(thread, {core})
        except (AttributeError, OSError):
            return


def _leave_when_idle(resting_since, idle_seconds):
    """A thread that ends the process once it has rested idle_seconds."""

    def watch():
        while True:
            since = resting_since[0]
            left = idle_seconds if since is None else since + idle_seconds - time.monotonic()
            if since is not None and left <= 0:
                os._exit(0)
            time.sleep(min(max(left, 0.05), 5.0))

    if idle_seconds < float("inf"):
        threading.Thread(target=watch, daemon=True).start()


if __name__ == "__main__":
    main()
