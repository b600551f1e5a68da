"""Configuration of the live node (ROS-free): topics, model, outputs, and how parameters are merged.

Every field of :class:`NodeConfig`, :class:`~mucaslam.ros.core.LiveSyncConfig`,
:class:`~mucaslam.select.policy.PolicyConfig`, :class:`~mucaslam.select.policy.StandbyConfig` and
:class:`~mucaslam.fusion.live.FusionNodeConfig` is also a ROS parameter of the same name in both nodes
(ROS 1: private ``~image_topics``, ``~tolerance_ms``, ``~policy``, ...; ROS 2: ``-p image_topics:=...``).
Precedence: command-line option > parameters > default. Lists may be given as lists or comma-separated strings.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from mucaslam.core.config import build, opt
from mucaslam.core.errors import ConfigError, RosError
from mucaslam.ros.core import LiveSyncConfig
from mucaslam.ros.fusion_node import FusionNodeConfig
from mucaslam.select.policy import PolicyConfig, PolicyKind, StandbyConfig
from mucaslam.select.selector import Backend
from mucaslam.sources.bagtopics import info_topic_for


@dataclass(frozen=True)
class NodeConfig:
    """Topics, model and outputs of the live selection node."""

    image_topics: tuple[str, ...] = opt((), "camera image topics; Image, or CompressedImage for '.../compressed'")
    cameras: tuple[str, ...] = opt((), "camera names, one per topic (default: derived from the topics)")
    info_topics: tuple[str, ...] = opt((), "CameraInfo topics, one per camera (default: <namespace>/camera_info)")
    model: str | None = opt(None, "selector model (.onnx, .pt, .safetensors); default: the shipped model")
    backend: Backend = opt(Backend.AUTO, "selector backend: auto, onnx, torch or numpy (features models)")
    threads: int | None = opt(None, "intra-op threads of the selector backend (default: its own choice)")
    selector_factory: str | None = opt(
        None, "MODULE:FUNCTION(policy_config, cameras) returning a Selector-like object (overrides --model)"
    )
    output_image_topic: str = opt("mucaslam/image_raw", "chosen camera's image (top-k: rank i>0 gets suffix _i+1)")
    output_info_topic: str = opt("mucaslam/camera_info", "chosen camera's CameraInfo, stamped like the image")
    selection_topic: str = opt("mucaslam/selection", "std_msgs/String JSON per set: chosen, scores, latency")
    diagnostics_topic: str = opt("/diagnostics", "diagnostic_msgs/DiagnosticArray (rates, misses, latency)")
    diagnostics_period_s: float = opt(1.0, "seconds between diagnostics messages")
    buff_size_mb: int = opt(16, "TCP receive buffer per image subscriber (640x480 BGR is ~0.9 MB per message)")
    stats_path: str | None = opt(None, "also write the counters as JSON here (every diagnostics period and at exit)")
    rerun: str | None = opt(None, "log the live selection to Rerun: FILE.rrd, spawn, or a rerun+http:// viewer URL")

    def resolved_cameras(self) -> tuple[str, ...]:
        if not self.image_topics:
            raise RosError("no camera topics: set ~image_topics (or --image-topics) to the N image topics")
        for what, values in (("image topic", self.image_topics), ("camera name", self.cameras)):
            repeated = sorted({v for v in values if values.count(v) > 1})
            if repeated:  # one topic as two cameras would feed the selector the same frames twice
                raise RosError(f"{what} {repeated[0]} is given {values.count(repeated[0])} times in {list(values)}; "
                               "each camera needs its own topic and name")
        if self.cameras:
            if len(self.cameras) != len(self.image_topics):
                raise RosError(
                    f"{len(self.cameras)} camera names for {len(self.image_topics)} image topics; "
                    "give one name per topic or none"
                )
            return self.cameras
        return camera_names(self.image_topics)

    def resolved_info_topics(self) -> tuple[str, ...]:
        if self.info_topics:
            if len(self.info_topics) != len(self.image_topics):
                raise RosError(f"{len(self.info_topics)} CameraInfo topics for {len(self.image_topics)} image topics")
            return self.info_topics
        return tuple(info_topic_for(t) for t in self.image_topics)


def is_compressed(topic: str) -> bool:
    return topic.rstrip("/").endswith("/compressed")


def _namespace(topic: str) -> str:
    parts = topic.rstrip("/").split("/")
    if is_compressed(topic):
        parts = parts[:-1]
    return "/".join(parts[:-1])


def camera_names(topics: tuple[str, ...]) -> tuple[str, ...]:
    """The topics' namespaces as names (``/cam3/image_raw`` -> ``cam3``); ``cam<i>`` when they do not differ."""
    names = tuple(_namespace(t).strip("/").replace("/", "_") for t in topics)
    if all(names) and len(set(names)) == len(names):
        return names
    return tuple(f"cam{i}" for i in range(len(topics)))


def _as_list(value: Any) -> Any:
    if isinstance(value, str):
        return tuple(v.strip() for v in value.split(",") if v.strip())
    return value


@dataclass(frozen=True)
class ResolvedConfig:
    node: NodeConfig
    sync: LiveSyncConfig
    policy: PolicyConfig
    fusion: FusionNodeConfig = dataclasses.field(default_factory=FusionNodeConfig)
    standby: StandbyConfig = dataclasses.field(default_factory=StandbyConfig)

    @property
    def n_outputs(self) -> int:
        """Image streams published: the policy's cameras, then the warm-standby ones."""
        return (self.policy.k if self.policy.policy is PolicyKind.TOP_K else 1) + self.standby.standby

    def to_jsonable(self) -> dict[str, Any]:
        from mucaslam.core.config import to_jsonable

        return {"node": to_jsonable(self.node), "sync": to_jsonable(self.sync), "policy": to_jsonable(self.policy),
                "fusion": to_jsonable(self.fusion), "standby": to_jsonable(self.standby)}


CONFIG_CLASSES: tuple[type, ...] = (NodeConfig, LiveSyncConfig, PolicyConfig, FusionNodeConfig, StandbyConfig)


def parameter_names() -> tuple[str, ...]:
    return tuple(f.name for cls in CONFIG_CLASSES for f in dataclasses.fields(cls))


def resolve(params: Mapping[str, Any], overrides: Mapping[str, Any]) -> ResolvedConfig:
    """Merge parameter values and command-line overrides (which win) into the configs."""
    merged = {**params, **overrides}
    unknown = sorted(set(merged) - set(parameter_names()))
    if unknown:
        raise RosError(f"unknown node parameter(s) {unknown}; known: {sorted(parameter_names())}")
    out: list[Any] = []
    for cls in CONFIG_CLASSES:
        names = {f.name for f in dataclasses.fields(cls)}
        values = {k: _as_list(v) if k in _TUPLE_FIELDS else v for k, v in merged.items() if k in names}
        try:
            out.append(build(cls, values))
        except ConfigError as err:
            raise RosError(f"bad node parameter: {err}") from err
    node, sync, policy, fusion, standby = out
    return ResolvedConfig(node, sync, policy, fusion, standby)


_TUPLE_FIELDS = frozenset({"image_topics", "cameras", "info_topics"})
