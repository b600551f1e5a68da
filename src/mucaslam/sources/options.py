"""Source options shared by every command that reads data (inspect, convert, label, select, ...)."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mucaslam.core.config import add_arguments, from_namespace, opt
from mucaslam.core.errors import SourceError
from mucaslam.core.sequence import Dataset, SyncConfig


@dataclass(frozen=True)
class SourceConfig:
    """How to open a source."""

    rig: Path | None = opt(None, "rig.yaml or Kalibr camchain.yaml; default: the source's own calibration")
    topics: tuple[str, ...] = opt((), "bag topics as CAMERA=TOPIC (repeatable); default: every image topic")
    fps: float | None = opt(None, "frame rate of video sources (default: the container's)")

    def topic_map(self) -> dict[str, str]:
        out: dict[str, str] = {}
        for item in self.topics:
            cam, sep, topic = item.partition("=")
            if not sep or not cam or not topic:
                raise SourceError(f"--topics entry {item!r} is not CAMERA=TOPIC (e.g. cam0=/cam0/image_raw)")
            if cam in out:
                raise SourceError(f"--topics names camera {cam!r} twice ({out[cam]} and {topic}); give each camera "
                                  "one topic")
            out[cam] = topic
        return out

    def open(self, path: Path) -> Dataset:
        from mucaslam.core.rig import load_rig
        from mucaslam.sources import detect_kind, open_dataset

        rig = load_rig(self.rig) if self.rig else None
        kind = detect_kind(Path(path))
        options: dict[str, Any] = {}
        if kind == "bag" and self.topics:
            options["topics"] = self.topic_map()
        if kind == "video" and self.fps is not None:
            options["fps"] = self.fps
        return open_dataset(Path(path), rig=rig, **options)


def add_source_arguments(parser: argparse.ArgumentParser, sync: bool = True) -> None:
    add_arguments(parser, SourceConfig)
    if sync:
        add_arguments(parser, SyncConfig)


def source_from_args(args: argparse.Namespace) -> tuple[SourceConfig, SyncConfig]:
    return from_namespace(SourceConfig, args), from_namespace(SyncConfig, args)
