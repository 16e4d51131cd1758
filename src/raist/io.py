"""Atomic file writing: a file is either absent or complete, never half-written."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import stat
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO, Any


def check_output_file(path: str | os.PathLike[str]) -> Path:
    """``path`` as a file that can be written: its folder made, writable, and not a folder itself.

    Commands call it on their output paths before the work, so that a wrong ``--out`` fails at
    once rather than after it.

    Raises:
        OSError: naming the path and what to do (``IsADirectoryError``, ``PermissionError``).
    """
    target = Path(path)
    if target.is_dir():
        raise IsADirectoryError(f"{target} is a folder; give the path of a file to write")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OSError(
            f"cannot create folder {target.parent} for {target.name}: {err.strerror}; "
            "choose a writable output folder"
        ) from err
    if not os.access(target.parent, os.W_OK):
        raise PermissionError(
            f"folder {target.parent} is not writable; choose a writable output folder"
        )
    return target


def _file_mode(target: Path) -> int:
    """The permission bits ``open(target, "w")`` would leave: the file's own, or 0666 less umask."""
    try:
        return stat.S_IMODE(target.stat().st_mode)
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], mode: str = "wb") -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path`` and rename it onto ``path`` on success.

    If the body raises (or the process is killed) the target is left untouched and the
    temporary file is removed (or, after a kill, left as ``.<name>.*.tmp``, which readers ignore).
    The file and then its folder are synced to disk, so that a finished write survives a crash.

    Args:
        path: final location of the file.
        mode: ``"wb"`` or ``"w"``.

    The file gets the permissions ``open`` would give it: those of the file it replaces, or
    0666 less the umask (not ``mkstemp``'s 0600). Text (``"w"``) is written as UTF-8, the
    encoding raist's readers expect, whatever the locale.

    Yields:
        The open temporary file.
    """
    target = check_output_file(path)
    with _beside(target) as (fd, _):
        os.fchmod(fd, _file_mode(target))  # mkstemp's 0600, as open() would have made it
        with os.fdopen(fd, mode, encoding=None if "b" in mode else "utf-8") as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())


@contextlib.contextmanager
def _beside(target: Path) -> Iterator[tuple[int, str]]:
    """A new temporary file beside ``target`` (its descriptor and path), renamed onto it.

    The body writes and closes the file. On success it replaces ``target`` and the folder is
    synced; if the body raises, the temporary file is removed and ``target`` is untouched.
    """
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        yield fd, tmp
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    _sync_folder(target.parent)


def _sync_folder(folder: Path) -> None:
    """Flush ``folder``'s entries to disk, so that a rename in it survives a power cut.

    Best effort: where a folder cannot be opened or synced (some file systems, Windows), the
    rename stands as the operating system keeps it.
    """
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_json(path: str | os.PathLike[str], obj: Any, indent: int | None = 2) -> None:
    """Write ``obj`` as JSON to ``path`` atomically."""
    with atomic_write(path, "w") as handle:
        json.dump(obj, handle, indent=indent, sort_keys=False)
        handle.write("\n")


def read_json_object(path: str | os.PathLike[str], fix: str) -> dict[str, Any]:
    """The JSON object stored in ``path``.

    Raises:
        ValueError: ``"<path> is damaged (<why>); <fix>"`` for a file that cannot be read, is
            not JSON (a torn copy, a hand edit) or holds a JSON value that is not an object.
    """
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as err:
        data, why = None, str(err)
    else:
        why = f"a JSON {type(data).__name__}, not an object"
    if not isinstance(data, dict):
        raise ValueError(f"{path} is damaged ({why}); {fix}")
    return data


def write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_write(path, "w") as handle:
        handle.write(text)


def link_or_copy(src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> None:
    """``dst`` as a hard link to ``src`` (a copy across file systems); kept if it exists.

    For dataset folders built from others (their clips and feature caches are never rewritten
    in place, so a link shares them safely). A copy is made beside ``dst`` and renamed onto it,
    so an interrupted copy leaves no ``dst`` (which a rerun would keep) but at most a
    ``.<name>.*.tmp``.
    """
    src, dst = Path(src), Path(dst)
    if dst.exists():
        return
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(src, dst)
    except OSError:
        with _beside(dst) as (fd, tmp):
            os.close(fd)
            shutil.copy2(src, tmp)
            with open(tmp, "rb") as handle:
                os.fsync(handle.fileno())


def error_message(err: BaseException) -> str:
    """The text of ``err`` for a one-line message.

    An ``OSError``'s reason with its file name (``str`` of one made by the system leads with
    the errno, its first argument); a ``KeyError``'s own message without the quotes ``str``
    adds.
    """
    if isinstance(err, OSError) and err.strerror and err.filename is not None:
        return f"{err.filename}: {err.strerror}"
    if isinstance(err, KeyError) and err.args and isinstance(err.args[0], str):
        return err.args[0]
    return str(err) or type(err).__name__


def digest_ids(*groups: Iterable[str]) -> str:
    """A short digest of groups of ids (clip ids), each in its order, for a record to compare.

    Two records of the same groups of ids, in the same order, have the same digest.
    """
    digest = hashlib.sha256()
    for ids in groups:
        digest.update("\n".join(ids).encode() + b"\0")
    return digest.hexdigest()[:16]
