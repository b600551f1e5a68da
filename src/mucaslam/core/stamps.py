"""One up-to-date mechanism for every stage: a stamp beside the output says what it was computed from.

A stage describes its work as a :class:`Stamp`: its name, the resolved config fields that change the result,
and a content digest of every input (frame files, the rig, a model's weights, a labels file). After it has
written its outputs it calls :meth:`Stamp.write`, which also records a digest of each output. A rerun calls
:meth:`Stamp.check` first: the work is skipped only when the stage, the config, every input digest and
every output digest are the same, so a replaced frame, a retrained model or an edited output is noticed
even when its size and modification time were kept. Digests read whole files (SHA-256); timestamps are
never trusted.

The stamp of ``out.parquet`` is ``out.parquet.stamp.json``; the stamp of a folder output is
``<folder>/stamp.json``. It is written last and atomically, so an interrupted run has none and is redone
(or resumed by the stage's own part files).
"""

from __future__ import annotations

import hashlib
import json
import os
import stat
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mucaslam.core.atomic import write_text_atomic
from mucaslam.core.errors import MucaslamError

STAMP_FORMAT = "mucaslam-stamp/1"
KEYS = ("format", "stage", "config", "inputs", "outputs")
"""The keys of a stamp file, in the order the docs list them."""
_CHUNK = 1 << 20


class StampError(MucaslamError):
    """An input that cannot be fingerprinted (missing, not a regular file, unreadable)."""


def regular_file(path: Path) -> bool:
    """True for a regular file (not a FIFO, socket or device, which could block a reader forever)."""
    try:
        return stat.S_ISREG(os.stat(path).st_mode)
    except OSError:
        return False


def digest_file(path: Path) -> str:
    """SHA-256 of a file's content; refuses anything but a regular file."""
    path = Path(path)
    if not regular_file(path):
        what = "does not exist" if not path.exists() else "is not a regular file"
        raise StampError(f"{path} {what}; an input must be a readable regular file")
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def digest_files(paths: Iterable[Path], root: Path | None = None) -> str:
    """One digest over several files: their names (relative to ``root``) and contents, order-independent."""
    h = hashlib.sha256()
    entries = []
    for p in paths:
        p = Path(p)
        name = str(p.relative_to(root)) if root is not None and p.is_relative_to(root) else str(p)
        entries.append((name, p))
    for name, p in sorted(entries):
        h.update(name.encode() + b"\0" + digest_file(p).encode() + b"\n")
    h.update(f"{len(entries)} files".encode())
    return h.hexdigest()


def digest_json(value: Any) -> str:
    """Digest of a JSON-able value (sorted keys: the same value always gives the same digest)."""
    return hashlib.sha256(json.dumps(value, sort_keys=True, default=str).encode()).hexdigest()


def _mapping(value: Any) -> dict[str, Any]:
    return value if isinstance(value, dict) else {}


def stamp_path(output: Path) -> Path:
    output = Path(output)
    return output / "stamp.json" if output.is_dir() else output.with_name(output.name + ".stamp.json")


@dataclass(frozen=True)
class Stamp:
    """What an output was computed from: ``stage``, the result-changing ``config``, input ``digests``."""

    stage: str
    config: Mapping[str, Any]
    inputs: Mapping[str, str] = field(default_factory=dict)

    def _outputs(self, output: Path, extra: Sequence[Path]) -> dict[str, str]:
        output = Path(output)
        files = list(extra)
        if output.is_file():
            files.insert(0, output)
        base = output if output.is_dir() else output.parent
        return {str(p.relative_to(base)) if p.is_relative_to(base) else str(p): digest_file(p) for p in files}

    def check(self, output: Path, outputs: Sequence[Path] = ()) -> str | None:
        """``None`` when ``output`` is up to date with this stamp; else why it is not, for the log."""
        output = Path(output)
        if not output.exists():
            return f"{output} does not exist"
        path = stamp_path(output)
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return f"{output} has no stamp ({path.name}): it was not finished by this version"
        except (OSError, ValueError) as err:
            return f"its stamp {path} is unreadable ({err})"
        if not isinstance(old, dict) or old.get("format") != STAMP_FORMAT:
            return f"its stamp {path} is not a {STAMP_FORMAT} stamp"
        if old.get("stage") != self.stage:
            return f"it was made by stage {old.get('stage')!r}, not {self.stage!r}"
        config = json.loads(json.dumps(dict(self.config), default=str))
        if old.get("config") != config:
            before = _mapping(old.get("config"))
            changed = sorted(k for k in set(before) | set(config) if before.get(k) != config.get(k))
            return f"the config changed ({', '.join(changed) or 'format'})"
        old_inputs = _mapping(old.get("inputs"))
        for name in sorted(set(old_inputs) | set(self.inputs)):
            if old_inputs.get(name) != self.inputs.get(name):
                return f"input {name!r} changed"
        try:
            now = self._outputs(output, outputs)
        except StampError as err:
            return f"an output is missing ({err})"
        before_out = _mapping(old.get("outputs"))
        if before_out != now:
            changed = sorted(k for k in set(now) | set(before_out) if now.get(k) != before_out.get(k))
            return f"output {', '.join(changed)} changed since it was written"
        return None

    def write(self, output: Path, outputs: Sequence[Path] = ()) -> Path:
        """Record this stamp for ``output`` (after every output is complete); returns the stamp's path."""
        values = (STAMP_FORMAT, self.stage, dict(self.config), dict(self.inputs), self._outputs(Path(output), outputs))
        data = dict(zip(KEYS, values, strict=True))
        path = stamp_path(Path(output))
        write_text_atomic(path, json.dumps(data, indent=1, sort_keys=True, default=str) + "\n")
        return path

    @staticmethod
    def read(output: Path) -> dict[str, Any] | None:
        """The stamp recorded for ``output`` (``stage``, ``config``, ``inputs``, ``outputs``), or None when it
        has none or it is unreadable: for a stage that must tell *which* input an old output came from."""
        try:
            data = json.loads(stamp_path(Path(output)).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        return data if isinstance(data, dict) and data.get("format") == STAMP_FORMAT else None

    @staticmethod
    def clear(output: Path) -> None:
        """Remove the stamp of ``output`` before rewriting it, so a run killed half-way is never 'up to date'."""
        path = stamp_path(Path(output))
        path.unlink(missing_ok=True)
