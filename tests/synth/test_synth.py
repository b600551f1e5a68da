"""Synthetic data: layout, determinism, ground truth agreeing with the images, rig export, resume."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest

from mucaslam.core.config import add_arguments, from_namespace
from mucaslam.core.errors import SynthError
from mucaslam.core.poses import read_tum
from mucaslam.core.rig import default_rig, load_rig
from mucaslam.sources.folder import open_folder
from mucaslam.synth.presets import Preset, SynthConfig, resolve
from mucaslam.synth.render import projection
from mucaslam.synth.trajectory import drive, plan_route
from mucaslam.synth.world import build_world


def _rot_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))


def _epipolar_px(p0: np.ndarray, p1: np.ndarray, K: np.ndarray, T_10: np.ndarray) -> np.ndarray:
    """Distance (px) of each ``p1`` from the epipolar line of ``p0`` under the relative pose ``T_10``."""
    t = T_10[:3, 3]
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    Kinv = np.linalg.inv(K)
    F = Kinv.T @ tx @ T_10[:3, :3] @ Kinv
    h0 = np.hstack([p0, np.ones((len(p0), 1))])
    h1 = np.hstack([p1, np.ones((len(p1), 1))])
    lines = h0 @ F.T
    return np.abs(np.sum(lines * h1, axis=1)) / np.hypot(lines[:, 0], lines[:, 1])


def test_layout_shapes_and_groundtruth(synth_test_root: Path) -> None:
    ds = open_folder(synth_test_root)
    assert sorted(ds.sequences) == ["seq1", "seq2", "seq3"]
    assert ds.rig.names == default_rig().names
    n = resolve(SynthConfig(preset=Preset.TEST)).sequences[0].frames
    for name, seq in ds.sequences.items():
        stamps_body, body = read_tum(synth_test_root / name / "groundtruth_body.txt")
        assert body.shape == (n, 4, 4)
        for cam in ds.rig.cameras:
            stamps = seq.timestamps(cam.name)
            assert len(stamps) == n
            assert np.array_equal(stamps, stamps_body)  # exact integers, though epoch-like (float64 rounds there)
            assert int(stamps[0]) >= 1_700_000_000 * 10**9 and int(stamps[1]) % 256 != 0
            assert np.all(np.diff(stamps) == 50_000_000)  # 20 FPS
            img = seq.frame(cam.name, 0).load()
            assert img.shape == (cam.height, cam.width) and img.dtype == np.uint8
            _, T_wc = read_tum(synth_test_root / name / f"groundtruth_{cam.name}.txt")
            np.testing.assert_allclose(T_wc, body @ cam.pose, atol=1e-5)
        heights = body[:, 2, 3]
        assert np.all(np.abs(heights) < 1e-6)  # a ground robot


def test_rig_export_matches_the_rendered_rig(synth_test_root: Path) -> None:
    rig = load_rig(synth_test_root / "rig.yaml")
    ref = default_rig()
    for a, b in zip(rig.cameras, ref.cameras, strict=True):
        np.testing.assert_allclose(a.K, b.K)
        np.testing.assert_allclose(a.pose, b.pose, atol=1e-9)


def test_images_span_featureless_and_textured_views(synth_test_root: Path) -> None:
    """Some views are nearly blank (few ORB corners), others rich: the contrast the selector is for."""
    orb = cv2.ORB_create(1000, 1.2, 8)
    ds = open_folder(synth_test_root)
    counts = [len(orb.detect(seq.frame(c, 0).load(), None)) for seq in ds.sequences.values() for c in ds.rig.names]
    assert min(counts) < 150
    assert max(counts) > 700


def test_groundtruth_agrees_with_the_images(synth_test_root: Path) -> None:
    """Essential matrix from ORB matches between two frames vs the ground-truth relative pose."""
    ds = open_folder(synth_test_root)
    orb = cv2.ORB_create(2000)
    bf = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)
    cv2.setRNGSeed(0)
    checked = 0
    for name, seq in ds.sequences.items():
        for cam in ds.rig.cameras:
            _, T_wc = read_tum(synth_test_root / name / f"groundtruth_{cam.name}.txt")
            i, j = 0, len(T_wc) - 1
            T_ji = np.linalg.inv(T_wc[j]) @ T_wc[i]  # x_j = R x_i + t, what recoverPose returns
            if np.linalg.norm(T_ji[:3, 3]) < 0.1:
                continue  # turning on the spot: no translation direction to compare
            k0, d0 = orb.detectAndCompute(seq.frame(cam.name, i).load(), None)
            k1, d1 = orb.detectAndCompute(seq.frame(cam.name, j).load(), None)
            if d0 is None or d1 is None:
                continue  # a blank wall: nothing to check here
            m = bf.match(d0, d1)
            if len(m) < 150:
                continue
            p0 = np.float32([k0[x.queryIdx].pt for x in m])
            p1 = np.float32([k1[x.trainIdx].pt for x in m])
            E, mask = cv2.findEssentialMat(p0, p1, cam.K, cv2.RANSAC, 0.999, 1.0)
            inliers, R, t, _ = cv2.recoverPose(E, p0, p1, cam.K, mask=mask)
            if inliers < 100:
                continue
            # near-planar views (a bookshelf) leave E a little ambiguous: loose pose bounds ...
            assert _rot_deg(R.T @ T_ji[:3, :3]) < 3.0, (name, cam.name)
            cos = float(t.ravel() @ T_ji[:3, 3] / np.linalg.norm(T_ji[:3, 3]))
            assert cos > np.cos(np.radians(30.0)), (name, cam.name)
            # ... and a tight one: the matches RANSAC kept lie on the epipolar lines of the GT pose
            inl = mask.ravel().astype(bool)
            assert np.median(_epipolar_px(p0[inl], p1[inl], cam.K, T_ji)) < 1.0, (name, cam.name)
            checked += 1
    assert checked >= 2


def test_projection_maps_opencv_pixels_to_gl_rows_without_flip() -> None:
    cam = default_rig().cameras[0]
    P = projection(cam)
    for u, v, z in ((0.0, 0.0, 2.0), (cam.width - 1.0, cam.height - 1.0, 5.0), (cam.cx, cam.cy, 1.0)):
        X = np.linalg.inv(cam.K) @ np.array([u, v, 1.0]) * z
        clip = P @ np.append(X, 1.0)
        ndc = clip[:3] / clip[3]
        # GL pixel centre of window column u / row v
        assert ndc[0] == pytest.approx((2 * u + 1) / cam.width - 1, abs=1e-9)
        assert ndc[1] == pytest.approx((2 * v + 1) / cam.height - 1, abs=1e-9)
        assert -1 < ndc[2] < 1


def test_same_seed_same_images_and_resume(synth_test_root: Path, tmp_path: Path) -> None:
    from mucaslam.synth.stage import run

    cfg = SynthConfig(out=tmp_path / "again", preset=Preset.TEST, frames=3, workers=1, chunk=2, progress=False)
    run(cfg)
    ref = open_folder(synth_test_root).sequences["seq2"]
    new = open_folder(tmp_path / "again").sequences["seq2"]
    for cam in ("cam0", "cam3"):
        for i in range(3):  # different chunking and worker count, same pixels
            assert np.array_equal(new.frame(cam, i).load(), ref.frame(cam, i).load())
    victim = new.path("cam1", 1)
    before = new.frame("cam1", 1).load()
    mtime = new.path("cam1", 0).stat().st_mtime_ns
    victim.unlink()
    run(cfg)  # same process: the renderer of the first run is reused
    assert np.array_equal(cv2.imread(str(victim), cv2.IMREAD_UNCHANGED), before)
    assert new.path("cam1", 0).stat().st_mtime_ns == mtime  # finished frames are kept
    other = tmp_path / "other"
    run(SynthConfig(out=other, preset=Preset.TEST, frames=2, seed=1, workers=1, progress=False))
    a = open_folder(other).sequences["seq2"].frame("cam0", 0).load()
    assert not np.array_equal(a, ref.frame("cam0", 0).load())


def test_any_rig_yaml(tmp_path: Path) -> None:
    from mucaslam.core.rig import save_rig
    from mucaslam.core.types import Rig
    from mucaslam.synth.stage import run

    small = default_rig(width=320, height=240)
    rig = Rig(cameras=(small.cameras[1], small.cameras[4]), name="two")
    save_rig(rig, tmp_path / "two.yaml")
    out = run(SynthConfig(out=tmp_path / "two", preset=Preset.TEST, rig=tmp_path / "two.yaml", frames=2,
                          workers=1, progress=False))
    ds = open_folder(out)
    assert ds.rig.names == ("cam1", "cam4")
    assert ds.sequences["seq1"].frame("cam4", 1).load().shape == (240, 320)
    assert not (out / "seq1" / "cam0").exists()


def test_depth_output_reprojects_onto_the_next_frame(tmp_path: Path) -> None:
    """Depth + ground truth warp frame 0 onto frame 1 of the same camera with a small photometric error."""
    from mucaslam.core.rig import save_rig
    from mucaslam.core.types import Rig
    from mucaslam.synth.stage import run

    rig = Rig(cameras=(default_rig().cameras[2],), name="one")
    save_rig(rig, tmp_path / "one.yaml")
    out = run(SynthConfig(out=tmp_path / "d", preset=Preset.TEST, rig=tmp_path / "one.yaml", frames=2, depth=True,
                          workers=1, progress=False))
    seq = open_folder(out).sequences["seq3"]
    cam = rig.cameras[0]
    stamps = seq.timestamps(cam.name)
    depth = cv2.imread(str(out / "seq3" / "depth" / cam.name / f"{stamps[0]}.png"), cv2.IMREAD_UNCHANGED)
    assert depth.dtype == np.uint16 and depth.shape == (cam.height, cam.width)
    z = depth.astype(np.float64) / 1000.0
    assert 0.3 < np.median(z[z > 0]) < 30.0
    _, T_wc = read_tum(out / "seq3" / f"groundtruth_{cam.name}.txt")
    v, u = np.mgrid[0:cam.height:4, 0:cam.width:4]
    zz = z[v, u]
    ok = zz > 0
    rays = np.linalg.inv(cam.K) @ np.stack([u[ok], v[ok], np.ones(ok.sum())])
    p1 = (np.linalg.inv(T_wc[1]) @ T_wc[0] @ np.vstack([rays * zz[ok], np.ones(ok.sum())]))[:3]
    uv1 = (cam.K @ (p1 / p1[2]))[:2]
    inside = (uv1[0] >= 0) & (uv1[0] < cam.width - 1) & (uv1[1] >= 0) & (uv1[1] < cam.height - 1)
    img0, img1 = seq.frame(cam.name, 0).load().astype(np.float64), seq.frame(cam.name, 1).load().astype(np.float64)
    warped = img1[np.round(uv1[1][inside]).astype(int), np.round(uv1[0][inside]).astype(int)]
    err = np.abs(warped - img0[v[ok][inside], u[ok][inside]])
    shuffled = np.abs(np.roll(warped, 997) - img0[v[ok][inside], u[ok][inside]])
    assert np.median(err) < 4.0
    assert np.median(err) < 0.5 * np.median(shuffled)


def test_no_coplanar_overlaps_the_draw_order_never_shows() -> None:
    """Overlapping coplanar surfaces z-fight (flickering stripes); then the image depends on the draw order."""
    from mucaslam.synth.render import Renderer, egl_available
    from mucaslam.synth.scene import build_scene, invert
    from mucaslam.synth.textures import texture_array

    if egl_available() is not None:
        pytest.skip(f"no EGL: {egl_available()}")
    rig = default_rig(width=320, height=240)
    renderer = Renderer(320, 240, texture_array(0))
    try:
        for spec in resolve(SynthConfig(preset=Preset.DEMO, frames=200)).sequences[:2]:
            scene = build_scene(spec, 20.0)
            renderer.set_world(spec, scene.world.triangles)
            for i in range(0, 200, 50):
                for cam in rig.cameras:
                    view = invert(scene.body_pose(scene.time(i)) @ cam.pose)
                    renderer.back_to_front = False
                    near_first = renderer.render(cam, [(view, None)])
                    renderer.back_to_front = True
                    renderer._eye = None  # force the re-sort
                    far_first = renderer.render(cam, [(view, None)])
                    assert np.mean(np.abs(near_first - far_first) > 0.02) < 1e-3, (spec.name, i, cam.name)
    finally:
        renderer.release()


def test_routes_stay_inside_the_building_and_move_at_robot_speeds() -> None:
    world = build_world(5, 3)
    route = plan_route(world, np.random.default_rng(1), min_length_m=80.0)
    traj = drive(route, 90.0)
    speed = np.hypot(np.diff(traj.x), np.diff(traj.y)) / np.diff(traj.t)
    assert speed.max() <= 1.0 + 1e-6
    assert (speed < 0.02).mean() > 0.01  # stops and turns on the spot
    assert np.percentile(speed, 90) > 0.3
    x0, x1, half = world.corridor
    rooms = [*world.rooms, world.hall]
    inside = [any(r.x0 - 0.3 <= x <= r.x1 + 0.3 and r.y0 - 0.3 <= y <= r.y1 + 0.3 for r in rooms)
              or (x0 <= x <= x1 + 0.3 and abs(y) <= half) for x, y in zip(traj.x, traj.y, strict=True)]
    assert all(inside)


def test_config_from_cli_and_bad_frames() -> None:
    parser = argparse.ArgumentParser()
    add_arguments(parser, SynthConfig)
    cfg = from_namespace(SynthConfig, parser.parse_args(["--preset", "paper", "--frames", "50", "--seed", "3"]))
    assert cfg.preset is Preset.PAPER and cfg.frames == 50 and cfg.seed == 3
    seqs = resolve(cfg).sequences
    assert [s.name for s in seqs] == ["seq1", "seq2", "seq3"]
    assert seqs[1].world_seed == seqs[2].world_seed != seqs[0].world_seed  # train seqs share a building
    with pytest.raises(SynthError, match="frames"):
        resolve(SynthConfig(frames=1))


def test_rerun_checks_the_render_by_content_and_refuses_other_options(tmp_path: Path) -> None:
    import os

    from mucaslam.core.errors import SynthError
    from mucaslam.synth.stage import run

    cfg = SynthConfig(out=tmp_path / "r", preset=Preset.TEST, frames=2, sequences=("seq1",), workers=1,
                      progress=False)
    run(cfg)
    seq = open_folder(tmp_path / "r").sequences["seq1"]
    victim, other = seq.path("cam2", 1), seq.path("cam3", 0)
    good = victim.read_bytes()
    kept = other.stat().st_mtime_ns
    st = victim.stat()
    victim.write_bytes(other.read_bytes())  # an edited frame under the same name and time
    os.utime(victim, ns=(st.st_atime_ns, st.st_mtime_ns))
    run(cfg)
    assert victim.read_bytes() == good  # found by content and rendered again, bit-identical
    assert other.stat().st_mtime_ns == kept  # untouched frames are kept
    run(cfg)  # up to date: nothing is written
    assert other.stat().st_mtime_ns == kept and victim.read_bytes() == good
    with pytest.raises(SynthError, match=r"other options \(seed\)"):
        run(dataclasses.replace(cfg, seed=5))
