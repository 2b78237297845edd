"""A helper process of batching.spread: runs fn(shared, item) on the items its parent sends.

    python -m jaxgrasp._src.helper

Started by the parent with pipes on stdin and stdout, in a session of its own (a Ctrl-C at the
terminal reaches the parent, which kills it). Messages are pickles: first (fn, shared, cache),
fn a module-level function and cache the parent's persistent cache folder (or None); then one
item at a time, each answered by ("ok", result) or ("error", message). It says ("ready", None)
once it can work, and stops at the end of its input.
"""

from __future__ import annotations

import os
import pickle
import sys


def main() -> None:
    # The protocol keeps the real stdout; anything the library prints goes to stderr instead.
    protocol_out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    protocol_in = sys.stdin.buffer
    # At once, as the parent may start this ahead of its work: jaxgrasp, and the Qhull of the
    # hull path, the work helpers do (frictional Algorithm 2; importing scipy.spatial made the
    # first restart 0.3-0.5 s longer).
    import scipy.spatial  # noqa: F401
    import threadpoolctl

    import jaxgrasp  # noqa: F401

    fn, shared, cache = pickle.load(protocol_in)  # imports fn's module
    if cache is not None:  # the parent's persistent cache: its kernels load instead of compiling
        from jaxgrasp._src.compilation import enable_persistent_cache

        enable_persistent_cache(cache)

    threadpoolctl.threadpool_limits(limits=1, user_api="blas")  # one core: the parent has the rest

    def send(message):
        pickle.dump(message, protocol_out, protocol=pickle.HIGHEST_PROTOCOL)
        protocol_out.flush()

    send(("ready", None))
    while True:
        try:
            item = pickle.load(protocol_in)
        except EOFError:
            return
        try:
            send(("ok", fn(shared, item)))
        except Exception as error:  # the parent raises it
            send(("error", f"{type(error).__name__}: {error}"))


if __name__ == "__main__":
    main()
