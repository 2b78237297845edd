"""Files written whole or not at all, and arrays kept in jaxgrasp's cache folder."""

from __future__ import annotations

import os
import secrets
import typing

import numpy as np


def write_atomic(path: str | os.PathLike, write: typing.Callable[[str], None]) -> None:
    """Calls write(temporary path) in path's folder, then renames it to path, so that a reader
    (or a run killed midway, SIGKILL included) never sees a partial file under `path`."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    # Not mkstemp, whose files are private (0600) whatever the umask: the result gets the
    # permissions of any other file the user writes there.
    while True:
        tmp = os.path.join(folder, f".tmp-{os.getpid()}-{secrets.token_hex(6)}")
        try:
            os.close(os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666))
            break
        except FileExistsError:
            continue
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def cached_arrays(
    path: str | os.PathLike, make: typing.Callable[[], dict[str, np.ndarray]]
) -> dict[str, np.ndarray]:
    """The arrays of the .npz file at path; when it cannot be read (absent, cut short, not an
    npz), make() and keep them there (a read-only cache: made again next time)."""
    try:
        with np.load(path) as saved:
            return {name: saved[name] for name in saved.files}
    except Exception:  # absent or damaged: make them again
        pass
    arrays = make()

    def save(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)

    try:
        write_atomic(path, save)
    except OSError:
        pass
    return arrays
