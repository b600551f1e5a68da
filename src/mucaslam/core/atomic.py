"""Atomic file writes: a reader never sees a half-written file, a killed writer leaves the old one.

A temporary file or folder is named ``.<name>.<pid>.<random>.tmp`` beside its target, so what a killed
writer left behind is recognisable: :func:`clean_stale_temps` removes the ones of a target (or of every
target in a folder) whose writer process is gone, and every atomic write of a path calls it first.
Temporary files are created with mode ``0o666`` minus the umask, like any ``open(path, "w")``, so the
renamed output has the mode the user expects (``tempfile.mkstemp`` would leave it ``0600``).
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import secrets
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import IO

log = logging.getLogger(__name__)

TEMP_SUFFIX = ".tmp"
_TEMP = re.compile(r"\.(?P<name>.+)\.(?P<pid>\d+)\.[0-9a-f]{8}\.tmp")


def temp_name(path: Path) -> Path:
    """A fresh temporary name beside ``path``, carrying this process's id."""
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}{TEMP_SUFFIX}")


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def clean_stale_temps(folder: Path, name: str | None = None) -> int:
    """Remove the temporary files and folders in ``folder`` (those of target ``name`` only, when given) whose
    writer process no longer runs; returns how many were removed."""
    folder = Path(folder)
    removed = 0
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return 0
    for entry in entries:
        match = _TEMP.fullmatch(entry.name)
        if match is None or (name is not None and match["name"] != name) or _alive(int(match["pid"])):
            continue
        path = Path(entry.path)
        try:
            if entry.is_dir(follow_symlinks=False):
                shutil.rmtree(path)
            else:
                path.unlink()
        except FileNotFoundError:
            continue
        except OSError as err:
            log.warning("cannot remove %s, left by a killed writer: %s", path, err)
            continue
        log.info("removed %s, left by a writer that was killed", path)
        removed += 1
    return removed


def make_temp_dir(path: Path) -> Path:
    """A new temporary folder beside ``path`` (stale ones of ``path`` are removed first)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_temps(path.parent, path.name)
    tmp = temp_name(path)
    tmp.mkdir()
    return tmp


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path`` in one rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_temps(path.parent, path.name)
    tmp = temp_name(path)
    os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))  # the umask applies, as for open()
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


@contextlib.contextmanager
def _replacing(path: Path, clean: bool) -> Iterator[IO[bytes]]:
    """A binary file to fill; when the block succeeds it is flushed to disk and renamed onto ``path``."""
    path = Path(path)
    if clean:
        path.parent.mkdir(parents=True, exist_ok=True)
        clean_stale_temps(path.parent, path.name)
    tmp = temp_name(path)
    try:
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileNotFoundError:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with open(fd, "wb") as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_bytes_atomic(path: Path, data: bytes, clean: bool = True) -> None:
    """Write ``data`` to ``path`` atomically; ``clean=False`` skips the scan for stale temporary files (a caller
    writing many files into one folder scans it once with :func:`clean_stale_temps`)."""
    with _replacing(path, clean) as fh:
        fh.write(data)


_FICLONE = 0x40049409  # Linux ioctl: share the source's blocks copy-on-write (btrfs, XFS, bcachefs)


def _clone_or_copy(src: IO[bytes], dst: IO[bytes]) -> None:
    """A reflink where the filesystem offers one (instant, and a write to either file never reaches the
    other), else a byte copy."""
    import fcntl

    try:
        fcntl.ioctl(dst.fileno(), _FICLONE, src.fileno())
    except OSError:
        shutil.copyfileobj(src, dst, 1 << 20)


def copy_file_atomic(src: Path, path: Path, clean: bool = True) -> None:
    """Copy ``src`` to ``path`` atomically: an independent file (a reflink or a copy, never a hard link, so a
    tool editing the copy in place cannot reach the source), that appears only complete (a full disk leaves
    the old file or none, never a truncated one). ``clean`` as for :func:`write_bytes_atomic`."""
    with open(src, "rb") as fin, _replacing(path, clean) as fout:
        _clone_or_copy(fin, fout)


def write_text_atomic(path: Path, text: str) -> None:
    write_bytes_atomic(path, text.encode("utf-8"))


@contextlib.contextmanager
def open_atomic(path: Path, mode: str = "w") -> Iterator[IO[str]]:
    """Open a text file for writing that appears under ``path`` only when the block succeeds."""
    with atomic_path(path) as tmp, open(tmp, mode, encoding="utf-8") as fh:
        yield fh
