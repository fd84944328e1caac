"""Atomic writes: a result, a reward or a learner is either all there or not there at all.

Everything is written into a temporary sibling (same folder, so the final step is a
rename on one file system) and renamed into place; an interrupted write leaves the
previous version, never a half-written one. A write that fails (disk full, read-only
folder) removes its temporary file and raises :class:`WriteError`, one line naming the
path and the cause.

Reading JSON somebody else wrote goes through :func:`load_json_limited`: the file's size
and nesting depth are checked *before* ``json.loads`` builds anything in memory (Python's
parser recurses, so ``[[[[...`` a million deep raises ``RecursionError``, not a
``ValueError``; and a 10 GB file would be read whole). NaN, Infinity and numbers that
overflow to inf are refused too: no pagar-bench file holds them. Weights somebody else
wrote go through :func:`read_safetensors` the same way: size capped before reading, a
pickle or zip refused before any parser sees it, NaN and inf refused.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import re
import shutil
import struct
import tempfile
import uuid
import zipfile
import zlib
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

import numpy as np

from pagar_bench.errors import CorruptFileError, PagarBenchError, UntrustedFileError

#: what reading a damaged zip archive or .npy member can raise (zlib's, zipfile's and numpy's own errors)
ARCHIVE_ERRORS = (OSError, EOFError, ValueError, KeyError, IndexError, TypeError, OverflowError, RuntimeError,
                  NotImplementedError, SyntaxError, zipfile.BadZipFile, zlib.error, struct.error)

#: Defaults of :func:`load_json_limited`: every pagar-bench JSON file is far below both.
MAX_JSON_BYTES = 1 << 20
MAX_JSON_DEPTH = 32
#: Default cap of :func:`read_safetensors`: a learner's weights with their optimiser moments
#: are a few MB on the suites' networks.
MAX_SAFETENSORS_BYTES = 1 << 30


class WriteError(PagarBenchError, OSError):
    """A result, reward or learner could not be written (disk full, read-only folder...);
    nothing partial was left behind. Also an ``OSError``, so code catching those still does."""


def _write_error(path: Path, e: OSError) -> WriteError:
    why = {errno.ENOSPC: "the disk is full", errno.EDQUOT: "the disk quota is exceeded",
           errno.EROFS: "the file system is read-only", errno.EACCES: "permission denied",
           errno.EPERM: "permission denied", errno.ENOTDIR: "a file on its path is not a folder"}.get(e.errno, e.strerror or str(e) or type(e).__name__)
    return WriteError(f"cannot write {path}: {why}; nothing was written there. "
                      "Free some space or pick a writable folder (--out), then run again")


@contextlib.contextmanager
def _as_write_error(path: Path) -> Iterator[None]:
    try:
        yield
    except WriteError:
        raise
    except OSError as e:
        raise _write_error(path, e) from None


def parse_json_limited(data: bytes | str, max_bytes: int = MAX_JSON_BYTES, max_depth: int = MAX_JSON_DEPTH,
                       *, what: str = "JSON") -> Any:
    """Parse JSON text after checking its size and nesting depth; refuse NaN and inf.

    Raises :class:`CorruptFileError` (a :class:`PagarBenchError`) naming ``what`` for
    oversized, too deeply nested, non-UTF-8 or invalid JSON. The depth is found by a
    bracket scan over the text with its strings blanked out (a regex and a numpy cumsum:
    cheap next to the parse, and nothing is built before it passes).
    """
    raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    if len(raw) > max_bytes:
        raise CorruptFileError(f"{what}: {len(raw):,} bytes, more than the {max_bytes:,} allowed; "
                               "not a pagar-bench file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise CorruptFileError(f"{what}: not UTF-8 text ({e.reason} at byte {e.start})") from None
    depth = json_depth(raw)
    if depth > max_depth:
        raise CorruptFileError(f"{what}: JSON nested {depth} deep, more than the {max_depth} allowed; "
                               "not a pagar-bench file")

    def finite(s: str) -> float:
        x = float(s)
        if not math.isfinite(x):
            raise ValueError(f"number {s[:20]} overflows")
        return x

    def no_constants(name: str) -> None:
        raise ValueError(f"{name} is not allowed")

    try:
        return json.loads(text, parse_float=finite, parse_constant=no_constants)
    except (ValueError, RecursionError) as e:  # JSONDecodeError is a ValueError; so are huge ints
        raise CorruptFileError(f"{what}: not valid JSON ({str(e)[:200]})") from None


_JSON_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.DOTALL)


def json_depth(raw: bytes) -> int:
    """Maximum nesting depth of ``[`` and ``{`` in JSON text (strings ignored; 0 for a scalar)."""
    body = np.frombuffer(_JSON_STRING.sub(b'""', raw), dtype=np.uint8)
    if body.size == 0:
        return 0
    step = ((body == ord("[")) | (body == ord("{"))).astype(np.int64) - ((body == ord("]")) | (body == ord("}")))
    return int(max(np.cumsum(step).max(), 0))


def load_json_limited(path: str | os.PathLike, max_bytes: int = MAX_JSON_BYTES, max_depth: int = MAX_JSON_DEPTH,
                      *, what: str | None = None) -> Any:
    """Read and parse the JSON file ``path``, refusing it before parsing when it is larger
    than ``max_bytes`` or nested deeper than ``max_depth``; NaN and inf are refused too.

    For every JSON file pagar-bench reads that someone else may have written (run records,
    learner.json, reward config.json, checkpoints, leaderboard submissions). Raises
    :class:`CorruptFileError`; a missing or unreadable file raises :class:`PagarBenchError`.
    """
    what = what or str(path)
    return parse_json_limited(read_limited(path, max_bytes, what=what, kind="a JSON file"), max_bytes, max_depth,
                              what=what)


def read_limited(path: str | os.PathLike, max_bytes: int, *, what: str | None = None, kind: str = "a file",
                 fix: str = "not a pagar-bench file") -> bytes:
    """The bytes of ``path``, refused (:class:`CorruptFileError`) when it is larger than
    ``max_bytes``, checked by size before reading and again by what was read (the file may
    grow meanwhile). A missing or unreadable file raises :class:`PagarBenchError`."""
    path = Path(path)
    what = what or str(path)
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise CorruptFileError(f"{what}: {size:,} bytes, more than the {max_bytes:,} allowed; {fix}")
        with open(path, "rb") as f:
            raw = f.read(max_bytes + 1)
    except FileNotFoundError:
        raise PagarBenchError(f"{what}: no such file") from None
    except IsADirectoryError:
        raise PagarBenchError(f"{what}: is a directory, expected {kind}") from None
    except OSError as e:
        raise PagarBenchError(f"{what}: cannot be read ({e.strerror or e})") from None
    if len(raw) > max_bytes:
        raise CorruptFileError(f"{what}: more than the {max_bytes:,} bytes allowed; {fix}")
    return raw


def read_safetensors_bytes(path: str | os.PathLike, max_bytes: int = MAX_SAFETENSORS_BYTES, *, fix: str) -> bytes:
    """The bytes of the safetensors file ``path``, read once with the size capped.

    Nothing that is not safetensors gets further: a pickle or a zip (``torch.save``, an SB3
    ``.zip``) renamed to it raises :class:`UntrustedFileError` (never unpickled); a file
    without the 8-byte length and JSON header, :class:`CorruptFileError`. ``fix``: what the
    reader should do instead, ending every message.
    """
    data = read_limited(path, max_bytes, kind="a safetensors file", fix=fix)
    # safetensors' framing first: its 8-byte header length may itself begin with the byte 0x80
    # (or the bytes "PK"); only what is not so framed is judged by the pickle and zip magic
    framed = len(data) >= 9 and data[8:9] == b"{" and int.from_bytes(data[:8], "little") <= len(data) - 8
    if not framed and (data[:1] == b"\x80" or data[:2] == b"PK"):
        raise UntrustedFileError(f"{path}: this is a pickle or zip file (torch.save, SB3 .zip), not safetensors; "
                                 f"pagar-bench never unpickles: {fix}")
    if not framed:
        raise CorruptFileError(f"{path}: not a safetensors file (no JSON header after the 8-byte length); {fix}")
    return data


def parse_safetensors(data: bytes, path: str | os.PathLike, *, fix: str, numpy: bool = False) -> dict[str, Any]:
    """The tensors (torch, or numpy with ``numpy=True``) of safetensors ``data`` read from
    ``path``; a malformed or truncated file, or a float tensor holding NaN or inf, raises
    :class:`CorruptFileError`."""
    if numpy:
        from safetensors.numpy import load as load_bytes
    else:
        from safetensors.torch import load as load_bytes
    try:
        tensors = load_bytes(data)
    except Exception as err:  # safetensors raises its own types (header, size, dtype), torch RuntimeError
        first = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise CorruptFileError(f"{path}: not a readable safetensors file ({first[:200]}); {fix}") from None
    for key, value in tensors.items():
        array = value if numpy else value.detach()
        floating = np.issubdtype(array.dtype, np.floating) if numpy else array.is_floating_point()
        if floating and not bool((np.isfinite(array) if numpy else array.isfinite()).all()):
            raise CorruptFileError(f"{path}: tensor {key} holds NaN or inf; {fix}")
    return tensors


def read_safetensors(path: str | os.PathLike, max_bytes: int = MAX_SAFETENSORS_BYTES, *, fix: str,
                     numpy: bool = False) -> dict[str, Any]:
    """:func:`read_safetensors_bytes` then :func:`parse_safetensors`: the one way pagar-bench
    reads weights it did not just write itself."""
    return parse_safetensors(read_safetensors_bytes(path, max_bytes, fix=fix), path, fix=fix, numpy=numpy)


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path`` (fsynced)."""
    path = Path(path)
    with _as_write_error(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    try:
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; results and caches are for sharing
        with _as_write_error(path):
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
    with _as_write_error(target):
        target.parent.mkdir(parents=True, exist_ok=True)
        return Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))


@contextlib.contextmanager
def atomic_dir(target: str | os.PathLike) -> Iterator[Path]:
    """Yield a fresh directory beside ``target`` to fill; on success it replaces ``target``,
    on failure it is removed and ``target`` is left as it was."""
    target = Path(target)
    tmp = temp_dir_beside(target)
    try:
        with _as_write_error(target):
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


def check_writable(directory: str | os.PathLike) -> Path:
    """Create ``directory`` if needed and prove a file can be written there (then removed).

    Raises :class:`WriteError` at once for a read-only or full folder, so a long run fails
    before it starts rather than when it saves its results.
    """
    directory = Path(directory)
    with _as_write_error(directory):
        directory.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-probe.", suffix=".tmp", dir=directory)
        try:
            os.write(fd, b"\0")
            os.fsync(fd)
        finally:
            os.close(fd)
            os.unlink(probe)
    return directory


@contextlib.contextmanager
def exclusive_lock(path: str | os.PathLike, busy: str) -> Iterator[None]:
    """Hold an exclusive advisory lock (``flock``) on the file ``path`` for the block, the
    holder's pid written in it; released when the block ends or the process dies. Another
    process holding it: :class:`PagarBenchError` with ``busy`` (``{pid}``: the holder's pid)."""
    import fcntl

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle = open(path, "a+")
    try:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            raise PagarBenchError(busy.replace("{pid}", handle.read().strip() or "?")) from None
        handle.seek(0)
        handle.truncate()
        handle.write(f"{os.getpid()}\n")
        handle.flush()
        yield
    finally:
        handle.close()  # releases the lock


@contextlib.contextmanager
def directory_lock(directory: str | os.PathLike, on_wait: Callable[[], None] | None = None, *,
                   busy: str | None = None) -> Iterator[None]:
    """Hold an exclusive advisory lock (``flock``) on the folder ``directory`` itself for the
    block, waiting for another holder to let go (``on_wait`` is called once first, if it must
    wait; with ``busy``, :class:`PagarBenchError` with that message instead of waiting);
    released when the block ends or the process dies. Locking the folder rather than a file
    in it leaves nothing behind in a folder whose files are all published."""
    import fcntl

    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise _write_error(directory, OSError(errno.EEXIST, "a file is there where a folder is needed"))
    with _as_write_error(directory):
        directory.mkdir(parents=True, exist_ok=True)
        fd = os.open(directory, os.O_RDONLY | os.O_DIRECTORY)
    try:
        with _as_write_error(directory):  # ENOLCK, or a file system without flock
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                if busy is not None:
                    raise PagarBenchError(busy) from None
                if on_wait is not None:
                    on_wait()
                fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def clean_interrupted_writes(directory: str | os.PathLike, names: Iterable[str] | None = None) -> None:
    """Undo what writers killed mid-write (``kill -9``, power loss) left in ``directory``.

    :func:`atomic_file` and :func:`atomic_dir` leave hidden ``.NAME.<random>.tmp`` entries,
    which are removed; :func:`replace_dir` killed between its two renames leaves the
    previous version as ``.NAME.<random>.old`` with ``NAME`` gone, which is put back (with
    ``NAME`` present it is the replaced version, removed). With ``names``, only entries of
    those ``NAME`` s are touched: a folder the user chose may hold hidden files of their own.
    """
    directory = Path(directory)
    if not directory.is_dir():
        return
    wanted = None if names is None else set(names)
    for entry in sorted(directory.iterdir()):
        name = entry.name
        if not name.startswith(".") or not name.endswith((".tmp", ".old")) or name.count(".") < 3:
            continue
        original = name[1:].rsplit(".", 2)[0]
        if wanted is not None and original not in wanted:
            continue
        if name.endswith(".tmp"):
            _remove(entry)
        elif (directory / original).exists():
            _remove(entry)
        else:
            os.replace(entry, directory / original)


def _remove(entry: Path) -> None:
    if entry.is_dir() and not entry.is_symlink():
        shutil.rmtree(entry, ignore_errors=True)
    else:
        entry.unlink(missing_ok=True)
