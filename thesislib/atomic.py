r"""Atomic file writes: every checkpoint, cache entry and results file of the library.

A file is written to a temporary file in the same folder (so the final rename never crosses
a file system), flushed to disk, and renamed over the target with :func:`os.replace`, which
POSIX guarantees to be atomic:

.. math:: \text{path} \leftarrow \begin{cases} \text{new contents} & \text{the write finished} \\
          \text{old contents (or nothing)} & \text{it failed or was killed} \end{cases}

so a run killed at any moment never leaves a half-written checkpoint, sample or table, and
never loses the previous one.  Temporary names are unique per call (:func:`tempfile.mkstemp`),
so two writers of the same target cannot clobber each other's temporary file; the last rename
wins.  Files get mode ``0o644`` (``mkstemp`` creates ``0o600``).

Thesis: infrastructure of the training runs of §3.4 and §4.4 (no equation)
"""
from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

__all__ = ["atomic_path", "write_bytes", "write_text", "write_json", "save_torch"]


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path to write to; on success it replaces ``path`` atomically.

    For writers that need a file name (``zipfile``, ``np.savez``, ``trimesh`` exports).  On an
    exception inside the block the temporary file is removed and ``path`` is left as it was.

    Parameters
    ----------
    path : str or path-like
        The target; its folder is created if missing.

    Yields
    ------
    pathlib.Path
        The temporary file (exists, empty), in the target's folder.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> target = pathlib.Path(tempfile.mkdtemp()) / "state.txt"
    >>> with atomic_path(target) as tmp:
    ...     _ = tmp.write_text("epoch 4")
    >>> target.read_text()
    'epoch 4'

    Thesis: §3.4.1, §4.4 (checkpoints and caches of the training runs; infrastructure, no equation)
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_bytes(path: str | os.PathLike, payload: bytes) -> Path:
    """Write ``payload`` to ``path`` atomically (all or nothing).

    Parameters
    ----------
    path : str or path-like
    payload : bytes

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    TypeError
        If ``payload`` is not bytes-like.

    Thesis: §3.4.1, §4.4 (checkpoints and caches of the training runs; infrastructure, no equation)
    """
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        raise TypeError(f"write_bytes: payload must be bytes, got {type(payload).__name__}")
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(payload)
    return Path(path)


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically.

    Parameters
    ----------
    path : str or path-like
    text : str

    Returns
    -------
    pathlib.Path

    Raises
    ------
    TypeError
        If ``text`` is not a str.

    Thesis: §3.4.1, §4.4 (checkpoints and caches of the training runs; infrastructure, no equation)
    """
    if not isinstance(text, str):
        raise TypeError(f"write_text: text must be a str, got {type(text).__name__}")
    return write_bytes(path, text.encode("utf-8"))


def write_json(path: str | os.PathLike, obj: Any, *, indent: int = 1,
               sort_keys: bool = False) -> Path:
    """Write ``obj`` as JSON (with a final newline) to ``path`` atomically.

    Parameters
    ----------
    path : str or path-like
    obj : JSON-serialisable
    indent : int
    sort_keys : bool

    Returns
    -------
    pathlib.Path

    Raises
    ------
    TypeError
        If ``obj`` is not JSON-serialisable (nothing is written).

    Thesis: §3.4.1, §4.4 (checkpoints and caches of the training runs; infrastructure, no equation)
    """
    return write_text(path, json.dumps(obj, indent=indent, sort_keys=sort_keys) + "\n")


def save_torch(obj: Any, path: str | os.PathLike) -> Path:
    """``torch.save(obj, path)``, atomically: serialised in memory first, then written.

    Parameters
    ----------
    obj : object
        Anything :func:`torch.save` takes (a checkpoint dict).
    path : str or path-like

    Returns
    -------
    pathlib.Path

    Thesis: §3.4.1, §4.4 (checkpoints and caches of the training runs; infrastructure, no equation)
    """
    import io

    import torch
    buf = io.BytesIO()
    torch.save(obj, buf)
    return write_bytes(path, buf.getvalue())
