"""Progress on stderr while a user waits: restarts done, their rate and the time left (tqdm).

The loops that finish restarts (batching.map_chunks for the JAX kernels, the host loops of the
frictional paths) call report(); a bar opened by `bar` counts them, from any thread.
"""

from __future__ import annotations

import contextlib
import threading

# A run shorter than this shows no bar at all.
DELAY_S = 1.0

_LOCK = threading.Lock()
_OPEN = []  # the bars open now; report() feeds the innermost


def report(done: int) -> None:
    """Counts `done` more restarts finished (from any thread; nothing when no bar is open)."""
    with _LOCK:
        if _OPEN:
            _OPEN[-1].update(done)


@contextlib.contextmanager
def bar(description: str, total: int, enabled: bool, unit: str = "restart"):
    """A tqdm bar of `total` restarts (or other units) on stderr while the block runs."""
    if not enabled or total == 0:
        yield
        return
    from tqdm import tqdm

    progress = tqdm(
        total=total,
        desc=description,
        unit=unit,
        delay=DELAY_S,
        dynamic_ncols=True,
        leave=False,
    )
    with _LOCK:
        _OPEN.append(progress)
    try:
        yield
    finally:
        with _LOCK:
            _OPEN.remove(progress)
        progress.close()
