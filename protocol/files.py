"""Atomic file writes: a reader sees the old file or the new one, never half of one.

Not a wire concern: it lives in ``protocol`` because that is the one package every service and
the tools on top may import, and daemon state, checkpoints, manifests and result files all need
the same write.

:func:`atomic_file` opens ``<name>.tmp`` beside the target; when the block ends normally the data
is flushed, fsynced, renamed over the target with ``os.replace`` and the directory is fsynced, so
the new file also survives a machine crash (``fsync=False`` skips both fsyncs: atomic against a
crashing process, not a crashing machine). When the block raises, the temporary file is removed
and the target is untouched. :func:`write_atomically` writes bytes or text (UTF-8) that way;
:func:`fsync_dir` is the directory fsync on its own (for a file created in place).
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import BinaryIO, Iterator


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike[str], fsync: bool = True) -> Iterator[BinaryIO]:
    """A binary file to write ``path``'s new content to; see the module doc."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as f:
            yield f
            f.flush()
            if fsync:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    if fsync:
        fsync_dir(path.parent)


def write_atomically(path: str | os.PathLike[str], data: bytes | str, fsync: bool = True) -> None:
    with atomic_file(path, fsync) as f:
        f.write(data.encode() if isinstance(data, str) else data)


def fsync_dir(path: str | os.PathLike[str]) -> None:
    """Make the directory's entries (a file just created or renamed in it) survive a machine crash."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


__all__ = ["atomic_file", "fsync_dir", "write_atomically"]
