"""What makes a synth folder up to date: the options that change a pixel, and every file it holds, by content.

A render into an existing folder resumes it (the renderer is deterministic, so the frames already there are
the ones it would write) only when the folder was rendered with the same options; other options are an error
rather than a folder of mixed renders. A finished render has a :class:`~mucaslam.core.stamps.Stamp` over its
images, ground truth and odometry: a rerun checks them by content, and re-renders any that were edited or
deleted.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mucaslam.core.config import to_jsonable
from mucaslam.core.errors import SynthError
from mucaslam.core.stamps import Stamp, digest_file, digest_json, regular_file
from mucaslam.core.types import Rig
from mucaslam.synth.presets import SynthConfig

# Fields that change how a render runs, which sequences it covers or which extra files it writes, never a pixel
# of a rendered frame.
RUNTIME_FIELDS = frozenset({"out", "workers", "progress", "sequences", "chunk", "depth"})


def result_options(config: SynthConfig) -> dict[str, Any]:
    data: dict[str, Any] = to_jsonable(config)
    return {k: v for k, v in data.items() if k not in RUNTIME_FIELDS}


def refuse_other_options(out: Path, config: SynthConfig, record_file: str) -> None:
    """A folder rendered with other options is never resumed: say which options differ."""
    try:
        old = json.loads((out / record_file).read_text(encoding="utf-8")).get("config", {})
    except FileNotFoundError:
        return
    except (OSError, ValueError, AttributeError) as err:
        raise SynthError(f"{out / record_file} is unreadable ({err}); render into another folder or delete it") from err
    before = {k: v for k, v in old.items() if k not in RUNTIME_FIELDS} if isinstance(old, dict) else {}
    now = result_options(config)
    changed = sorted(k for k in set(before) | set(now) if before.get(k) != now.get(k))
    if changed:
        raise SynthError(f"{out} holds a render with other options ({', '.join(changed)}); render into another "
                         "folder or delete it")


def stamp_for(config: SynthConfig, rig: Rig, sequences: Sequence[str]) -> Stamp:
    return Stamp("synth", result_options(config),
                 {"rig": digest_json(to_jsonable(rig)), "sequences": digest_json(sorted(sequences))})


def drop_edited(out: Path, outputs: Sequence[Path]) -> int:
    """Delete the outputs whose content differs from the last finished render's stamp (they are rendered or
    written again); returns how many."""
    old = Stamp.read(out)
    recorded = old.get("outputs", {}) if old else {}
    dropped = 0
    for path in outputs:
        want = recorded.get(str(path.relative_to(out)))
        if want is not None and regular_file(path) and digest_file(path) != want:
            path.unlink()
            dropped += 1
    return dropped
