"""``mucaslam slam``: every requested stream of one dataset, one after another, then their comparison."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from mucaslam.core.config import opt
from mucaslam.core.errors import SlamError
from mucaslam.core.outputs import holds_output_lock
from mucaslam.core.sequence import SyncConfig
from mucaslam.fusion import FusionConfig
from mucaslam.select.policy import PolicyConfig
from mucaslam.slam.compare import write_comparison
from mucaslam.slam.config import SlamConfig
from mucaslam.slam.runs import run_stream
from mucaslam.sources.options import SourceConfig


@dataclass(frozen=True)
class SlamRun:
    """The ``slam`` stage: which dataset and streams, how each stream runs and is fused, where results go."""

    dataset: Path = opt(Path("."), "dataset (folder with rig.yaml, EuRoC, bag)", cli=False)
    out: Path = opt(Path("runs/slam"), "output folder: <out>/<stream>/, summary.json, comparison.md", cli=False)
    streams: tuple[str, ...] = opt(("cam0",), "camN, selected, oracle and/or all (one after another)", cli=False)
    slam: SlamConfig = opt(SlamConfig(), "how each stream runs ORB-SLAM3", cli=False)
    policy: PolicyConfig = opt(PolicyConfig(), "switching policy of the selected and oracle streams", cli=False)
    fusion: FusionConfig = opt(FusionConfig(), "how SLAM and wheel odometry are fused", cli=False)
    source: SourceConfig = opt(SourceConfig(), "how the source is opened (--rig, --topics, --odometry)", cli=False)
    sync: SyncConfig = opt(SyncConfig(), "how frame sets are formed (as for the choices: --mode, ...)", cli=False)


@holds_output_lock
def run(config: SlamRun) -> Path:
    """Run every stream (each skipped when up to date), write ``comparison.md`` / ``tracking.png``;
    returns ``summary.json``."""
    if not config.streams:
        raise SlamError("no stream to run: pass --stream camN, selected, oracle or all")
    from mucaslam.core.recorder import check_target

    check_target(config.slam.rerun)  # before the streams run, not when their poses are logged at the end
    dataset = config.source.open(config.dataset)
    summary = Path(config.out) / "summary.json"
    for stream in config.streams:
        summary = run_stream(dataclasses.replace(config.slam, stream=stream), dataset, Path(config.out),
                             config.policy, config.fusion, config.sync)
    write_comparison(summary, Path(config.out))
    return summary
