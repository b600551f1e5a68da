"""World styles (``mucaslam.synth.world.WorldStyle``): the paper preset's calibrated texture layout."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mucaslam.synth.presets import PAPER_STYLE, Preset, SynthConfig, resolve
from mucaslam.synth.textures import FEATURE_POOR, Tex
from mucaslam.synth.world import CLASSIC, World, build_world, panel_material

RICH_LAYERS = [int(t) for t in Tex if t not in FEATURE_POOR and t != Tex.FRAME]


def _wall_areas(world: World) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per vertical triangle: area, textured or not, centre x, centre y."""
    t = world.triangles.reshape(-1, 3, 7).astype(np.float64)
    area = 0.5 * np.linalg.norm(np.cross(t[:, 1, :3] - t[:, 0, :3], t[:, 2, :3] - t[:, 0, :3]), axis=1)
    vertical = np.ptp(t[:, :, 2], axis=1) > 1e-6
    rich = np.isin(t[:, 0, 5].astype(int), RICH_LAYERS)
    centre = t[:, :, :2].mean(axis=1)
    return area[vertical], rich[vertical], centre[vertical, 0], centre[vertical, 1]


def _rich_share(world: World) -> float:
    area, rich, _, _ = _wall_areas(world)
    return float((area * rich).sum() / area.sum())


def test_paper_preset_uses_the_calibrated_style_and_the_others_the_classic_one() -> None:
    for preset, style in ((Preset.PAPER, PAPER_STYLE), (Preset.DEMO, CLASSIC), (Preset.TEST, CLASSIC)):
        assert {s.style for s in resolve(SynthConfig(preset=preset)).sequences} == {style}


def test_styles_are_deterministic_in_the_seed() -> None:
    a, b = build_world(11, 3, style=PAPER_STYLE), build_world(11, 3, style=PAPER_STYLE)
    c = build_world(12, 3, style=PAPER_STYLE)
    np.testing.assert_array_equal(a.triangles, b.triangles)
    assert a.triangles.shape != c.triangles.shape or not np.array_equal(a.triangles, c.triangles)
    # the classic style ignores the per-wall knobs (demo and test worlds stay as they were)
    knobs = dataclasses.replace(CLASSIC, blank_share=0.9, dim_share=0.5, extra_posters=0)
    np.testing.assert_array_equal(build_world(11, 3).triangles, build_world(11, 3, style=knobs).triangles)


def test_paper_style_has_no_dark_rooms_and_more_texture_on_average() -> None:
    seeds = range(8)
    paper = [build_world(s, 4, style=PAPER_STYLE) for s in seeds]
    classic = [build_world(s, 4) for s in seeds]
    assert all(r.light > 0.5 for w in paper for r in w.rooms)
    assert any(r.light < 0.3 for w in classic for r in w.rooms)
    assert np.mean([_rich_share(w) for w in paper]) > np.mean([_rich_share(w) for w in classic]) + 0.05


def test_blank_walls_get_no_textured_panels() -> None:
    rng = np.random.default_rng(0)
    kinds = {panel_material(rng, PAPER_STYLE.blank_richness) for _ in range(500)}
    assert kinds <= {"paint", "dust", "glass", "window"}
    assert {"brick", "books", "poster"} <= {panel_material(rng, PAPER_STYLE.rich_richness) for _ in range(500)}


@pytest.mark.parametrize("seed", [3, 11, 23])
def test_corridor_sides_alternate_blank_and_textured_runs(seed: int) -> None:
    world = build_world(seed, 5, style=PAPER_STYLE)
    x0, x1, half = world.corridor
    area, rich, cx, cy = _wall_areas(world)
    bins = np.arange(x0, x1, 2.5)
    textured = {}
    for side in (1, -1):  # textured surfaces within 0.45 m in front of each corridor wall (posters, shelves)
        near = (np.abs(cy - side * half) < 0.45) & (np.abs(cy) <= half + 0.01)
        base = np.abs(cy - side * half) < 0.006
        textured[side] = np.array([(area * rich)[near & (cx >= b) & (cx < b + 2.5)].sum()
                                   / max(area[base & (cx >= b) & (cx < b + 2.5)].sum(), 1e-9) > 0.02 for b in bins])
    for side in (1, -1):
        assert textured[side].any() and np.mean(~textured[side]) > 0.3  # texture, and long blank stretches
    assert np.sum(textured[1] & textured[-1]) <= 1  # the two sides' textured runs (almost) never face each other


def test_clean_style_paints_blank_walls_without_corners() -> None:
    import cv2

    from mucaslam.synth.presets import PAPER_CLEAN_STYLE
    from mucaslam.synth.textures import CLEAN_PAINT, texture_array

    layers = texture_array(0)
    assert layers.shape[0] == CLEAN_PAINT + 1  # appended after the posters: the other layers keep their indices
    fast = cv2.FastFeatureDetector_create(7)  # ORB-SLAM3's fallback FAST threshold
    assert len(fast.detect(layers[CLEAN_PAINT])) == 0
    assert np.std(layers[CLEAN_PAINT]) < np.std(layers[Tex.PAINT])  # no scuffs
    clean = {int(v) for v in build_world(11, 3, style=PAPER_CLEAN_STYLE).triangles[:, 5]}
    plain = {int(v) for v in build_world(11, 3, style=PAPER_STYLE).triangles[:, 5]}
    assert CLEAN_PAINT in clean and CLEAN_PAINT not in plain
    assert Tex.CEILING in plain and Tex.CEILING not in clean and Tex.FLOOR not in clean


def test_sequences_option_renders_a_subset_with_the_same_seeds() -> None:
    from mucaslam.core.errors import SynthError
    from mucaslam.core.rig import default_rig
    from mucaslam.synth.stage import Job, plan_tasks

    config = SynthConfig(preset=Preset.PAPER_CLEAN, frames=40, sequences=("seq1",))
    tasks = plan_tasks(Job(config, resolve(config), default_rig()))
    assert {t.seq_index for t in tasks} == {0} and len(resolve(config).sequences) == 3
    with pytest.raises(SynthError, match="seq9"):
        resolve(SynthConfig(preset=Preset.PAPER, sequences=("seq9",)))
