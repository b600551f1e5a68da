"""The synth configuration and its presets (``paper``, ``paper-clean``, ``route``, ``route-hard``, ``demo``, ``test``).

Every preset writes ``seq1``, ``seq2``, ``seq3``. ``seq2`` and ``seq3`` drive through the same building
(training: they overlap in space); ``seq1`` drives through another building placed 300 m away
(validation: it never crosses them).
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass
from pathlib import Path

from mucaslam.core.config import opt
from mucaslam.core.errors import SynthError
from mucaslam.synth.odometry import OdometryNoise
from mucaslam.synth.trajectory import TurnStyle
from mucaslam.synth.world import CLASSIC, WorldStyle


class Preset(enum.Enum):
    PAPER = "paper"
    PAPER_CLEAN = "paper-clean"
    ROUTE = "route"
    ROUTE_HARD = "route-hard"
    DEMO = "demo"
    TEST = "test"


@dataclass(frozen=True)
class SynthConfig:
    """What to render; ``None`` fields take the preset's value."""

    out: Path = opt(Path("data/demo"), "output dataset folder", cli=False)
    preset: Preset = opt(Preset.DEMO, "paper: 3 long sequences; paper-clean: paper with freshly painted blank walls; "
                         "route / route-hard: 150 s drives where every fixed camera is often blind; "
                         "demo: ~2 min to render; test: seconds")
    sequences: tuple[str, ...] = opt((), "render only these sequences (default: all three)")
    seed: int = opt(0, "seed of worlds, routes and sensor noise (same seed, same images)")
    rig: Path | None = opt(None, "rig.yaml or Kalibr camchain to render (default: the paper's 6-camera rig)")
    frames: int | None = opt(None, "frames per sequence (default: the preset's)")
    workers: int = opt(0, "render processes, each with its own EGL context (0: one per available core)")
    motion_blur: bool | None = opt(None, "render sub-frames over the exposure time when the image moves")
    max_subframes: int = opt(4, "most sub-frames per image for motion blur")
    rolling_shutter_ms: float | None = opt(None, "row readout time (0: global shutter)")
    movers: bool = opt(True, "people-sized boxes walking through corridors and the hall")
    msaa: int = opt(0, "multisample anti-aliasing samples (costs ~2.5x on llvmpipe; the lens blur anti-aliases)")
    lens_blur: float = opt(0.6, "Gaussian point-spread sigma in pixels (optics; also anti-aliases edges)")
    depth: bool = opt(False, "also write 16-bit depth PNGs in millimetres to <seq>/depth/<cam>/")
    chunk: int = opt(40, "frames per work unit (resume granularity)")
    progress: bool = opt(True, "show a progress bar")
    turn_style: TurnStyle | None = opt(None, "corners: spot (stop and turn in place, the hard case for monocular "
                                       "SLAM), arc (keep driving along arcs) or mixed (arcs round the hall, spot "
                                       "turns at doors and in rooms); default: the preset's (mixed for route "
                                       "presets, else spot)")
    arc_radius_m: float = opt(0.6, "smallest turn radius with --turn-style arc")
    odometry: OdometryNoise = opt(OdometryNoise(), "wheel odometry model of <seq>/odometry.txt", cli=False)


@dataclass(frozen=True)
class SequenceSpec:
    """One sequence: which building (``world_seed``, ``origin``), which way round, which time window."""

    name: str
    world_seed: int
    origin: tuple[float, float]
    route_seed: int
    reverse: bool
    start_s: float
    frames: int
    rooms_per_side: int
    style: WorldStyle = CLASSIC
    turn_style: TurnStyle = TurnStyle.SPOT
    arc_radius_m: float = 0.6


@dataclass(frozen=True)
class Resolved:
    """A :class:`SynthConfig` with the preset's choices filled in."""

    sequences: tuple[SequenceSpec, ...]
    motion_blur: bool
    rolling_shutter_ms: float


_DEFAULTS = {
    # frames, rooms per side, start offsets per sequence (s), motion blur, rolling shutter (ms)
    Preset.PAPER: (3000, 5, (3.0, 3.0, 6.0), True, 0.0),
    Preset.PAPER_CLEAN: (3000, 5, (3.0, 3.0, 6.0), True, 0.0),
    Preset.ROUTE: (3000, 5, (3.0, 3.0, 6.0), True, 0.0),
    Preset.ROUTE_HARD: (3000, 5, (3.0, 3.0, 6.0), True, 0.0),
    Preset.DEMO: (200, 4, (30.0, 12.0, 40.0), True, 0.0),
    Preset.TEST: (10, 2, (5.0, 5.0, 9.0), False, 0.0),
}


# The paper preset's texture, calibrated against the paper's label statistics (good features 0..~1000,
# mean camera ~386, best camera ~691, threshold 350 mid-distribution; docs/synth.md "Calibration"): walls
# are blank or rich one by one, the corridor sides alternate in anti-correlated runs, no room is dark but
# some walls are in shadow, and rich panels carry an extra poster.
PAPER_STYLE = WorldStyle(per_room=False, dark_rooms=0.0, blank_share=0.5, blank_richness=-0.0625, rich_richness=1.0,
                         run_m=(6.0, 14.0), dim_share=0.12, dim_light=0.15, extra_posters=0)
# The same worlds with the blank walls freshly painted (no scuffs, no windows or glass): ORB-SLAM3's grid
# FAST (threshold down to 7) keeps tracking on the scuffed paint of PAPER_STYLE's blank walls, here it cannot.
PAPER_CLEAN_STYLE = dataclasses.replace(PAPER_STYLE, clean_blank=True)
# The route presets: the clean style's blank walls in longer runs, more of them blank and more in deep shadow, so
# every fixed camera faces blank or dark walls for long stretches (synth/visibility.py checks the design on the
# floor plan; docs/synth.md gives the shares per seed). route-hard has fewer textured walls and darker shadows.
ROUTE_STYLE = dataclasses.replace(PAPER_CLEAN_STYLE, blank_share=0.6, run_m=(8.0, 16.0), dim_share=0.1,
                                  dim_light=0.1, rich_walls=2)
ROUTE_HARD_STYLE = dataclasses.replace(PAPER_CLEAN_STYLE, blank_share=0.7, run_m=(10.0, 20.0), dim_share=0.15,
                                       dim_light=0.06, rich_walls=1)
ROUTE_PRESETS = (Preset.ROUTE, Preset.ROUTE_HARD)
_STYLES = {Preset.PAPER: PAPER_STYLE, Preset.PAPER_CLEAN: PAPER_CLEAN_STYLE, Preset.ROUTE: ROUTE_STYLE,
           Preset.ROUTE_HARD: ROUTE_HARD_STYLE, Preset.DEMO: CLASSIC, Preset.TEST: CLASSIC}


def resolve(config: SynthConfig) -> Resolved:
    """Sequence specs and effect switches for ``config`` (deterministic in ``config.seed``)."""
    frames, rooms, starts, blur, rs = _DEFAULTS[config.preset]
    n = config.frames if config.frames is not None else frames
    if n < 2:
        raise SynthError(f"--frames {n}: need at least 2 frames per sequence (labels match consecutive frames)")
    s = config.seed * 1000
    building_a, building_b = s + 11, s + 23
    # the paper preset's seq3 leaves from the same corridor end as seq2 (another route through other
    # rooms), so even short renders overlap; demo's seq3 drives the building the other way round
    reverse3 = config.preset not in (Preset.PAPER, Preset.PAPER_CLEAN, *ROUTE_PRESETS)
    style = _STYLES[config.preset]
    if config.arc_radius_m <= 0:
        raise SynthError(f"--arc-radius-m {config.arc_radius_m}: the turn radius must be positive")
    turn_style = config.turn_style or (TurnStyle.MIXED if config.preset in ROUTE_PRESETS else TurnStyle.SPOT)
    turns = (turn_style, float(config.arc_radius_m))
    seqs = (
        SequenceSpec("seq1", building_a, (0.0, 300.0), s + 1, False, starts[0], n, rooms, style, *turns),
        SequenceSpec("seq2", building_b, (0.0, 0.0), s + 2, False, starts[1], n, rooms, style, *turns),
        SequenceSpec("seq3", building_b, (0.0, 0.0), s + 3, reverse3, starts[2], n, rooms, style, *turns),
    )
    unknown = set(config.sequences) - {q.name for q in seqs}
    if unknown:
        raise SynthError(f"--sequences {sorted(unknown)}: the presets write seq1, seq2, seq3")
    return Resolved(
        seqs,
        blur if config.motion_blur is None else config.motion_blur,
        rs if config.rolling_shutter_ms is None else float(config.rolling_shutter_ms),
    )
