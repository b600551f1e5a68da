"""What the players (``tests/ros1_player.py``, ``tests/ros2_player.py``) record of the node's answers, and its file.

The record is JSON lines: a header (the player's counts plus ``images``, the last ``diagnostics``, what else the
player adds) and one line per selection message with ``received_mono_ns`` and ``e2e_ms`` (answer received - last
frame of its set published; ``CLOCK_MONOTONIC`` is shared by every process of the machine).
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any


class Answers:
    """The node's answers as they arrive (thread-safe: subscriber callbacks run in other threads)."""

    def __init__(self, image_topics: list[str]) -> None:
        self.lines: list[dict[str, Any]] = []
        self.images: dict[str, list[tuple[int, str, str]]] = {t: [] for t in image_topics}
        self.diagnostics: list[dict[str, Any]] = []
        self.extra: dict[str, list[Any]] = {}
        self.lock = threading.Lock()
        self.last_ns = time.monotonic_ns()

    def on_selection_text(self, text: str) -> None:
        now = time.monotonic_ns()
        body = json.loads(text)
        body["received_mono_ns"] = now
        with self.lock:
            self.lines.append(body)
            self.last_ns = now

    def add_image(self, topic: str, stamp_ns: int, frame_id: str, encoding: str) -> None:
        with self.lock:
            self.images[topic].append((stamp_ns, frame_id, encoding))

    def add_diagnostics(self, statuses: list[tuple[str, int, str, dict[str, str]]]) -> None:
        with self.lock:
            self.diagnostics.append({name: {"level": level, "message": message, "values": values}
                                     for name, level, message, values in statuses})

    def add(self, key: str, item: Any) -> None:
        with self.lock:
            self.extra.setdefault(key, []).append(item)

    def dump(self, path: Path, header: dict[str, Any], sent: dict[int, int] | None = None) -> int:
        """Write the record; ``sent``: set stamp -> when its last frame went out (for ``e2e_ms``)."""
        with self.lock:
            lines = list(self.lines)
            header = {**header, "images": self.images, "diagnostics": self.diagnostics[-3:],
                      "n_diagnostics": len(self.diagnostics), **self.extra}
        for line in lines:
            t = (sent or {}).get(int(line["stamp_ns"]))
            line["e2e_ms"] = (line["received_mono_ns"] - t) / 1e6 if t is not None else None
        with path.open("w") as fh:
            fh.write(json.dumps(header) + "\n")
            for line in lines:
                fh.write(json.dumps(line) + "\n")
        return len(lines)
