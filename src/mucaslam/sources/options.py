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
    odometry: Path | None = opt(None, "wheel odometry as a TUM file (T_odom_body), for any source; with several "
                                "sequences the file sits in a folder named after its sequence (seq1/odometry.txt)")
    odometry_topic: str | None = opt(None, "nav_msgs/Odometry topic of a bag (default: its only one, if any)")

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
        if self.odometry_topic is not None:
            if kind != "bag":
                raise SourceError(f"--odometry-topic {self.odometry_topic}: {path} is a {kind} source, not a bag; "
                                  "give its odometry as a TUM file with --odometry FILE")
            options["odometry_topic"] = self.odometry_topic
        if kind == "video" and self.fps is not None:
            options["fps"] = self.fps
        dataset = open_dataset(Path(path), rig=rig, **options)
        if self.odometry is not None:
            from mucaslam.sources.odometry import attach_odometry

            attach_odometry(dataset, self.odometry)
        return dataset


def add_source_arguments(parser: argparse.ArgumentParser, sync: bool = True) -> None:
    add_arguments(parser, SourceConfig)
    if sync:
        add_arguments(parser, SyncConfig)


def source_from_args(args: argparse.Namespace) -> tuple[SourceConfig, SyncConfig]:
    return from_namespace(SourceConfig, args), from_namespace(SyncConfig, args)
