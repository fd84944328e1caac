"""Atomic writes: a result, a reward or a learner is either all there or not there at all.

Everything is written into a temporary sibling (same folder, so the final step is a
rename on one file system) and renamed into place; an interrupted write leaves the
previous version, never a half-written one.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
import uuid
from pathlib import Path
from typing import Any, Iterator


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path`` (fsynced)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; results and caches are for sharing
    try:
        yield Path(tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json_atomic(path: str | os.PathLike, data: Any, indent: int = 2) -> None:
    """Write ``data`` as standard JSON (no NaN) to ``path``, atomically."""
    text = json.dumps(data, indent=indent, sort_keys=True, allow_nan=False) + "\n"
    with atomic_file(path) as tmp:
        tmp.write_text(text)


def temp_dir_beside(target: str | os.PathLike) -> Path:
    """A fresh hidden directory next to ``target`` (to fill, then :func:`replace_dir`)."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))


@contextlib.contextmanager
def atomic_dir(target: str | os.PathLike) -> Iterator[Path]:
    """Yield a fresh directory beside ``target`` to fill; on success it replaces ``target``,
    on failure it is removed and ``target`` is left as it was."""
    target = Path(target)
    tmp = temp_dir_beside(target)
    try:
        yield tmp
        os.chmod(tmp, 0o755)  # mkdtemp makes 0700
        replace_dir(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def replace_dir(src: Path, target: Path) -> None:
    """Move the finished directory ``src`` to ``target``, replacing a previous one there.

    The swap is two renames; if the second fails the previous directory is put back.
    """
    if not target.exists():
        os.replace(src, target)
        return
    old = target.parent / f".{target.name}.{uuid.uuid4().hex[:8]}.old"
    os.replace(target, old)
    try:
        os.replace(src, target)
    except BaseException:
        os.replace(old, target)
        raise
    shutil.rmtree(old, ignore_errors=True)
