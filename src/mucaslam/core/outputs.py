"""Where a stage may write: one writer at a time per output, never onto or into an input, never outside OUT.

* :func:`output_lock` holds an advisory ``fcntl`` lock on ``.<name>.lock`` beside an output for the whole run
  (the OS releases it when the process ends, ``kill -9`` included). A second run waits up to
  :data:`LOCK_WAIT_S` and then refuses with one line naming the holder (pid and command). Locks are
  re-entrant within a process, so a stage that runs another stage on the same output does not lock itself out.
* :func:`refuse_aliases` refuses an output that is an input, contains one, or lies inside an input folder
  (a sequence's or camera's folder), after resolving symlinks and ``..``.
* :func:`inside` refuses a path that resolves outside the folder the stage owns (a symlink planted in OUT,
  a ``..`` in a sequence name).
* :func:`claim_folder` records which stage owns a run folder (``<folder>/owner.json``), so one stage never
  replaces another stage's run without ``--overwrite``.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import functools
import json
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Protocol, TypeVar

from mucaslam.core.atomic import write_text_atomic
from mucaslam.core.errors import OutputError

LOCK_WAIT_S = 2.0  # how long a second run waits for the first before refusing
OWNER_FILE = "owner.json"
_POLL_S = 0.05
_held: dict[str, tuple[int, int]] = {}  # lock file -> (fd, depth) held by this process
_command: list[str] = []  # what this process runs, as a lock's holder describes it (set by the CLI)


def describe_command(argv: Iterable[str]) -> None:
    """Name this process's command in the locks it takes (the CLI passes ``mucaslam VERB ...``)."""
    _command[:] = list(argv)


def lock_path(output: Path) -> Path:
    """The lock file of ``output``: ``.<name>.lock`` beside it (a folder output's lock is outside the folder,
    so replacing or removing the folder never removes its lock)."""
    output = Path(os.path.abspath(output))
    return output.with_name(f".{output.name}.lock")


def _holder(fd: int) -> str:
    try:
        data = json.loads(os.pread(fd, 4096, 0).decode("utf-8") or "{}")
    except (OSError, ValueError):
        data = {}
    if not isinstance(data, dict) or "pid" not in data:
        return "another process (it has not said which yet)"
    return f"pid {data['pid']} ({data.get('command', '?')})"


def _acquire(path: Path, wait_s: float) -> int:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    deadline = time.monotonic() + wait_s
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            break
        except OSError as err:
            if err.errno not in (errno.EAGAIN, errno.EACCES) or time.monotonic() >= deadline:
                holder = _holder(fd)
                os.close(fd)
                if err.errno not in (errno.EAGAIN, errno.EACCES):
                    raise
                raise OutputError(
                    f"{path.with_name(path.name[1:-5])} is being written by {holder}; wait for it to finish "
                    f"(or stop it; a rerun resumes), or choose another output (lock {path})"
                ) from err
            time.sleep(_POLL_S)
    command = _command or [Path(sys.argv[0]).name, *sys.argv[1:]]
    record = json.dumps({"pid": os.getpid(), "command": " ".join(command)})
    os.ftruncate(fd, 0)
    os.pwrite(fd, record.encode("utf-8"), 0)
    return fd


@contextlib.contextmanager
def output_lock(*outputs: Path | None, wait_s: float = LOCK_WAIT_S) -> Iterator[None]:
    """Hold the write lock of every given output (``None`` entries are skipped) for the block."""
    paths = sorted({str(lock_path(Path(os.path.realpath(o)))) for o in outputs if o is not None})
    taken: list[str] = []
    try:
        for key in paths:
            fd, depth = _held.get(key, (-1, 0))
            if depth == 0:
                fd = _acquire(Path(key), wait_s)
            _held[key] = (fd, depth + 1)
            taken.append(key)
        yield
    finally:
        for key in reversed(taken):
            fd, depth = _held[key]
            if depth == 1:
                del _held[key]
                os.ftruncate(fd, 0)  # no holder any more (a finished run leaves the same empty file as any other)
                os.close(fd)  # releases the flock; the file stays (unlinking it would race a waiting run)
            else:
                _held[key] = (fd, depth - 1)


class _WritesOut(Protocol):
    @property
    def out(self) -> Path | str: ...


_Config = TypeVar("_Config", bound=_WritesOut)


def holds_output_lock(run: Callable[[_Config], Path]) -> Callable[[_Config], Path]:
    """A stage's ``run(config)`` that holds the write lock of ``config.out`` (:func:`output_lock`) for the whole
    run: one run at a time writes it; a second waits briefly, then refuses naming the first."""

    @functools.wraps(run)
    def locked(config: _Config) -> Path:
        with output_lock(Path(config.out)):
            return run(config)

    locked.__doc__ = (f"{run.__doc__ or ''}\n\nHolds the write lock of ``config.out`` for the whole run "
                      "(:func:`mucaslam.core.outputs.holds_output_lock`).")
    return locked


def _real(path: Path) -> Path:
    return Path(os.path.realpath(path))


def refuse_aliases(outputs: Mapping[str, Path | None], input_files: Iterable[Path],
                   input_dirs: Iterable[Path] = ()) -> None:
    """Raise :class:`OutputError` when an output (``what -> path``) is an input file or folder, contains one,
    or lies inside an input folder (``input_dirs``: folders whose content is read as input, such as a sequence's
    or a camera's; not a dataset's root, where a labels file may live). Paths are compared after resolving
    symlinks and ``..``."""
    files = {_real(p) for p in input_files}
    dirs = {_real(p) for p in input_dirs}
    for what, out in outputs.items():
        if out is None:
            continue
        real = _real(out)
        if real in files or real in dirs:
            raise OutputError(f"{what} {out} is an input of this run; writing it would destroy the input: "
                              "choose another path")
        inner = next((p for p in sorted(files | dirs) if real in p.parents), None)
        if inner is not None:
            raise OutputError(f"{what} {out} contains the input {inner}; writing it would replace or mix with the "
                              "input: choose a folder outside the dataset")
        outer = next((d for d in sorted(dirs) if d in real.parents), None)
        if outer is not None:
            raise OutputError(f"{what} {out} lies inside the input folder {outer}; a later run would read it as "
                              "input: choose a path outside it")


def refuse_folder_aliases(what: str, folder: Path, written: Iterable[str], input_files: Iterable[Path],
                          input_dirs: Iterable[Path]) -> None:
    """:func:`refuse_aliases` for an output folder a stage writes the entries ``written`` into (its own names):
    the folder may hold an input file it never writes (a bag beside its conversion), but no input folder, and
    no entry it writes may be or hold an input."""
    dirs = list(input_dirs)
    refuse_aliases({what: folder}, [], dirs)
    files = list(input_files)
    for name in written:
        refuse_aliases({what: Path(folder) / name}, files, dirs)


def inside(root: Path, path: Path) -> Path:
    """``path`` when it resolves (symlinks and ``..`` followed) inside ``root``; else :class:`OutputError`."""
    real_root, real = _real(root), _real(path)
    if real != real_root and real_root not in real.parents:
        raise OutputError(f"{path} resolves to {real}, outside the output folder {root} (a symlink or '..' in "
                          "the way); remove it, or choose another output folder")
    return path


_owned: dict[str, str] = {}  # run folders this process holds -> the stage that claimed them


@contextlib.contextmanager
def run_folder(folder: Path, stage: str, overwrite: bool) -> Iterator[Path]:
    """Hold ``folder`` as ``stage``'s run for the block: its write lock, and its owner record
    (:func:`claim_folder`). A stage run inside another on the same folder (``fit`` training into its own
    folder) works under the outer stage's claim."""
    key = os.path.realpath(folder)
    with output_lock(folder):
        if key in _owned:
            yield Path(folder)
            return
        claim_folder(folder, stage, overwrite)
        _owned[key] = stage
        try:
            yield Path(folder)
        finally:
            del _owned[key]


def claim_folder(folder: Path, stage: str, overwrite: bool) -> None:
    """Record that ``stage`` owns the run folder ``folder``; refuse a folder another stage owns unless
    ``overwrite``. A folder without a record is claimed (it holds no stage's run, or one made before records)."""
    folder = Path(folder)
    record = folder / OWNER_FILE
    try:
        owner = json.loads(record.read_text(encoding="utf-8")).get("stage")
    except FileNotFoundError:
        owner = None
    except (OSError, ValueError, AttributeError) as err:
        raise OutputError(f"{record} is unreadable ({err}); it says which stage owns {folder}: delete it only "
                          "if the folder is yours") from err
    if owner == stage:
        return
    if owner is not None and not overwrite:
        raise OutputError(f"{folder} holds a '{owner}' run; 'mucaslam {stage}' would replace it: choose another "
                          "output folder, or pass --overwrite to replace it")
    write_text_atomic(record, json.dumps({"stage": stage}) + "\n")
