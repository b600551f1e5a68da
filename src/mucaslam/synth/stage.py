"""``run(config) -> Path``: render a preset into the folder layout, in parallel, resuming finished frames.

Work units are ``(sequence, camera, chunk of frames)``; each worker process keeps one EGL context. A
frame's pixels depend only on the seed, the sequence, the camera and the frame index (auto-exposure looks
at a fixed window of earlier frames, noise is seeded per frame), so the number of workers, the chunk size
and interrupted runs do not change the images.

Output: ``<out>/rig.yaml``, ``<out>/synth.json`` (resolved config), ``<out>/seqN/camK/<timestamp_ns>.png``
(grey uint8), ``<out>/seqN/groundtruth_body.txt`` (T_world_body) and ``groundtruth_camK.txt``
(T_world_cam), TUM format; ``<out>/seqN/odometry.txt`` (wheel odometry T_odom_body, TUM, see
:mod:`mucaslam.synth.odometry`); with ``depth``: ``<out>/seqN/depth/camK/<timestamp_ns>.png`` (uint16 mm).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import multiprocessing as mp
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from mucaslam.core.atomic import write_text_atomic
from mucaslam.core.config import to_jsonable
from mucaslam.core.errors import MucaslamError, SynthError
from mucaslam.core.extras import require
from mucaslam.core.outputs import holds_output_lock
from mucaslam.core.poses import write_tum
from mucaslam.core.progress import progress_bar
from mucaslam.core.rig import default_rig, load_rig
from mucaslam.core.stamps import Stamp
from mucaslam.core.types import Rig
from mucaslam.sources.folder import ODOMETRY_FILE, FolderWriter
from mucaslam.synth.odometry import OdometryNoise, draw_errors, odometry_rng, simulate
from mucaslam.synth.presets import Resolved, SynthConfig, resolve
from mucaslam.synth.render import Renderer, egl_available
from mucaslam.synth.resume import drop_edited, refuse_other_options, stamp_for
from mucaslam.synth.scene import T0_NS, Scene, build_scene, frame_views, invert, render_depth_mm, rig_rate
from mucaslam.synth.sensor import AE_WINDOW, auto_exposure, develop, meter_value, noise_bank
from mucaslam.synth.textures import texture_array

F32 = NDArray[np.float32]

log = logging.getLogger(__name__)
CONFIG_FILE = "synth.json"


@dataclass(frozen=True)
class Task:
    seq_index: int
    cam_index: int
    start: int
    stop: int


@dataclass(frozen=True)
class Job:
    """Everything a worker needs (picklable)."""

    config: SynthConfig
    resolved: Resolved
    rig: Rig


_STATE: dict[str, Any] = {}


def _renderer(job: Job, width: int, height: int) -> Renderer:
    key = (width, height, job.config.msaa, job.config.seed)
    if _STATE.get("key") != key:
        if "renderer" in _STATE:
            _STATE["renderer"].release()
        _STATE["renderer"] = Renderer(width, height, texture_array(job.config.seed), samples=job.config.msaa)
        _STATE["key"] = key
    renderer: Renderer = _STATE["renderer"]
    return renderer


def frame_path(out: Path, seq: str, cam: str, stamp: int, depth: bool = False) -> Path:
    return out / seq / "depth" / cam / f"{stamp}.png" if depth else out / seq / cam / f"{stamp}.png"


def render_task(job: Job, task: Task) -> int:
    """Render the missing frames of one work unit; returns how many images were written."""
    spec = job.resolved.sequences[task.seq_index]
    camera = job.rig.cameras[task.cam_index]
    scene = build_scene(spec, rig_rate(job.rig))
    out = job.config.out
    todo = [i for i in range(task.start, task.stop)
            if not frame_path(out, spec.name, camera.name, scene.timestamp(i)).exists()
            or (job.config.depth and not frame_path(out, spec.name, camera.name, scene.timestamp(i), True).exists())]
    if not todo:
        return 0
    renderer = _renderer(job, camera.width, camera.height)
    renderer.set_world((spec.world_seed, spec.rooms_per_side, spec.origin, spec.style), scene.world.triangles)
    noise = noise_bank(camera.width, camera.height, job.config.seed)
    T_bc = camera.pose
    todo_set = set(todo)
    meters: list[float] = []
    written = 0
    for i in range(max(0, task.start - AE_WINDOW + 1), task.stop):
        t = scene.time(i)
        movers = scene.movers_at(t, job.config.movers)
        view = invert(scene.body_pose(t) @ T_bc)
        meters.append(meter_value(renderer.render_meter(camera, view, movers)))
        if i not in todo_set:
            continue
        exposure = auto_exposure(meters)
        views, sub_times = frame_views(scene, camera, t, exposure, job.resolved.motion_blur,
                                       job.config.max_subframes, job.resolved.rolling_shutter_ms)
        radiance = renderer.render(camera, views, functools.partial(_movers, scene, sub_times, job.config.movers),
                                   n_sub=len(sub_times))
        rng = np.random.default_rng([job.config.seed, task.seq_index, task.cam_index, i])
        image = develop(radiance, exposure, rng, noise, job.config.lens_blur)
        stamp = scene.timestamp(i)
        _write_png(frame_path(out, spec.name, camera.name, stamp), image)
        if job.config.depth:
            depth = render_depth_mm(renderer, camera, view, movers)
            _write_png(frame_path(out, spec.name, camera.name, stamp, True), depth)
        written += 1
    return written


def _write_png(path: Path, image: NDArray[Any]) -> None:
    """Encode and rename into place: atomic for readers, no fsync (a lost frame is re-rendered on resume)."""
    ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise SynthError(f"cannot encode {path} as PNG (shape {image.shape}, dtype {image.dtype})")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(buf.tobytes())
    os.replace(tmp, path)


def _movers(scene: Scene, times: list[float], enabled: bool, k: int) -> F32 | None:
    return scene.movers_at(times[k], enabled)


def _init_worker(threads: int) -> None:
    os.environ["LP_NUM_THREADS"] = str(threads)


def plan_tasks(job: Job) -> list[Task]:
    tasks = []
    chunk = max(1, job.config.chunk)
    for si, spec in enumerate(job.resolved.sequences):
        if job.config.sequences and spec.name not in job.config.sequences:
            continue  # the other sequences keep their indices (noise seeds), so their images do not change
        for ci in range(len(job.rig.cameras)):
            tasks += [Task(si, ci, s, min(spec.frames, s + chunk)) for s in range(0, spec.frames, chunk)]
    return tasks


def _missing(job: Job, task: Task, scene: Scene) -> int:
    spec = job.resolved.sequences[task.seq_index]
    cam = job.rig.cameras[task.cam_index].name
    return sum(not frame_path(job.config.out, spec.name, cam, scene.timestamp(i)).exists()
               for i in range(task.start, task.stop))


def write_groundtruth(out: Path, scene: Scene, rig: Rig) -> None:
    """``groundtruth_body.txt`` (T_world_body) and ``groundtruth_<cam>.txt`` (T_world_cam) at frame times."""
    n = scene.spec.frames
    stamps = np.array([scene.timestamp(i) for i in range(n)], dtype=np.int64)
    body = np.stack([scene.body_pose(scene.time(i)) for i in range(n)])
    seq_dir = out / scene.spec.name
    write_tum(seq_dir / "groundtruth_body.txt", stamps, body)
    for cam in rig.cameras:
        write_tum(seq_dir / f"groundtruth_{cam.name}.txt", stamps, body @ cam.pose)


def write_odometry(out: Path, scene: Scene, noise: OdometryNoise) -> Path:
    """``odometry.txt``: simulated wheel odometry from the first to the last frame at ``noise.rate_hz``."""
    last = scene.timestamp(scene.spec.frames - 1)
    period = round(1e9 / noise.rate_hz)
    stamps = np.arange(T0_NS, last + 1, period, dtype=np.int64)
    if stamps[-1] != last:
        stamps = np.append(stamps, np.int64(last))
    times = scene.spec.start_s + (stamps - T0_NS).astype(np.float64) / 1e9
    poses, _ = simulate(scene.trajectory, times, noise, odometry_rng(scene.spec.route_seed))
    path = out / scene.spec.name / ODOMETRY_FILE
    write_tum(path, stamps, poses)
    return path


def _odometry_errors(config: SynthConfig, resolved: Resolved) -> dict[str, Any]:
    """The fixed odometry errors each sequence draws (the same draws :func:`write_odometry` makes)."""
    return {spec.name: to_jsonable(draw_errors(config.odometry, odometry_rng(spec.route_seed)))
            for spec in resolved.sequences}


def _available_cores() -> int:
    """CPU cores this process may run on (its affinity mask, not the machine's count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def _check_renderer() -> None:
    """Fail in the main process, with one clear line, before any worker starts."""
    require("moderngl", "synth", "the synthetic renderer")
    require("skimage", "synth", "synthetic textures")
    reason = egl_available()
    if reason is not None:
        raise SynthError(f"cannot create a headless EGL OpenGL context ({reason}); install Mesa's EGL: "
                         "scripts/system-deps.sh (libegl1 libegl-mesa0 libgl1-mesa-dri)")


def _rig(config: SynthConfig) -> Rig:
    rig = load_rig(config.rig) if config.rig is not None else default_rig()
    distorted = [c.name for c in rig.cameras if any(c.distortion)]
    if distorted:
        log.warning("synth renders pinhole images: the distortion of %s in %s is not applied (the images are "
                    "undistorted ones)", ", ".join(distorted), config.rig)
    return rig


@holds_output_lock
def run(config: SynthConfig) -> Path:
    """Render ``config`` into ``config.out``; frames already on disk are kept (a rerun resumes)."""
    config = dataclasses.replace(config, out=Path(config.out))
    rig = _rig(config)
    resolved = resolve(config)
    job = Job(config, resolved, rig)
    out = Path(config.out)
    FolderWriter(out, rig)
    if config.odometry.rate_hz <= 0:
        raise SynthError(f"--odometry-rate-hz {config.odometry.rate_hz}: the odometry rate must be positive")
    refuse_other_options(out, config, CONFIG_FILE)
    rate = rig_rate(rig)
    scenes = [build_scene(spec, rate) for spec in resolved.sequences]
    wanted = [s for s in scenes if not config.sequences or s.spec.name in config.sequences]
    outputs = _outputs(out, wanted, rig, config.depth)
    stamp = stamp_for(config, rig, [s.spec.name for s in wanted])
    reason = stamp.check(out, outputs)
    if reason is None:
        log.info("synth: %s is up to date (%d files checked by content)", out, len(outputs))
        return out
    dropped = drop_edited(out, outputs)
    if dropped:
        log.warning("synth: %d file(s) in %s differ from the finished render; writing them again", dropped, out)
    Stamp.clear(out)
    record = {"config": to_jsonable(config), "resolved": to_jsonable(resolved),
              "odometry_errors": _odometry_errors(config, resolved)}
    write_text_atomic(out / CONFIG_FILE, json.dumps(record, indent=2, sort_keys=True))
    for scene in wanted:
        write_groundtruth(out, scene, rig)
        write_odometry(out, scene, config.odometry)
    tasks = [t for t in plan_tasks(job) if config.depth or _missing(job, t, scenes[t.seq_index]) > 0]
    total = sum(t.stop - t.start for t in plan_tasks(job))
    todo = sum(_missing(job, t, scenes[t.seq_index]) for t in tasks)
    cores = _available_cores()
    workers = min(config.workers or cores, max(1, len(tasks)))
    log.info("synth %s: %d sequences x %d cameras, %d images, %d to render with %d worker(s)",
             config.preset.value, len({t.seq_index for t in plan_tasks(job)}), len(rig.cameras), total, todo, workers)
    if todo and "renderer" not in _STATE:
        _check_renderer()
    start = time.perf_counter()
    written = 0
    with progress_bar(total=todo, desc=f"synth {config.preset.value}", unit="img", disable=not config.progress) as bar:
        if workers <= 1 or len(tasks) <= 1:
            for task in tasks:
                n = render_task(job, task)
                written += n
                bar.update(n)
        else:
            threads = max(1, cores // workers)
            ctx = mp.get_context("spawn")  # EGL contexts and forked GL state do not mix
            with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker, initargs=(threads,)) as pool:
                futures = [pool.submit(render_task, job, t) for t in tasks]
                try:
                    for fut in as_completed(futures):
                        n = fut.result()
                        written += n
                        bar.update(n)
                except MucaslamError:
                    raise
                except BrokenProcessPool as err:  # a worker died; most often a script without a main guard
                    raise SynthError(
                        "the render workers stopped before finishing (BrokenProcessPool). From a Python script, "
                        "call mucaslam.synth.run() under `if __name__ == \"__main__\":` (each worker process imports "
                        "the script again), or pass workers=1") from err
                except Exception as err:
                    raise SynthError(f"a render worker failed: {type(err).__name__}: {err}") from err
    elapsed = time.perf_counter() - start
    if written:
        log.info("synth: %d images in %.1f s = %.1f images/s (%.2f frame sets/s of %d cameras) -> %s",
                 written, elapsed, written / elapsed, written / elapsed / len(rig.cameras), len(rig.cameras), out)
    else:
        log.info("synth: nothing to render, %s is complete", out)
    stamp.write(out, outputs)
    return out


def _outputs(out: Path, scenes: list[Scene], rig: Rig, depth: bool) -> list[Path]:
    """Every file a finished render of ``scenes`` holds (images, depth, ground truth, odometry)."""
    files = [out / CONFIG_FILE]
    for scene in scenes:
        name = scene.spec.name
        files += [out / name / "groundtruth_body.txt", out / name / ODOMETRY_FILE]
        for cam in rig.cameras:
            files.append(out / name / f"groundtruth_{cam.name}.txt")
            stamps = [scene.timestamp(i) for i in range(scene.spec.frames)]
            files += [frame_path(out, name, cam.name, s) for s in stamps]
            files += [frame_path(out, name, cam.name, s, True) for s in stamps] if depth else []
    return files

