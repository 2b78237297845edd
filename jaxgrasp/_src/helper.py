"""A helper process of batching.spread: runs fn(shared, item) on the items its parent sends.

    python -m jaxgrasp._src.helper

Started by the parent with pipes on stdin and stdout, in a session of its own (a Ctrl-C at the
terminal reaches the parent, which kills it). Messages are pickles: first (fn, shared), fn a
module-level function; then one item at a time, each answered by ("ok", result) or
("error", message). It says ("ready", None) once it can work, and stops at the end of its input.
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
    import threadpoolctl

    import jaxgrasp  # noqa: F401  (at once: the parent may start this ahead of its work)

    fn, shared = pickle.load(protocol_in)  # imports fn's module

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
