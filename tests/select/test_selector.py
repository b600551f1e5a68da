from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mucaslam.core.errors import ImageDecodeError, SelectorError
from mucaslam.core.types import FrameRef, FrameSet
from mucaslam.select.policy import PolicyConfig, PolicyKind
from mucaslam.select.selector import Selector, SelectorConfig

pytest.importorskip("onnxruntime", reason="the onnx extra is not installed")
torch = pytest.importorskip("torch")

CAMS = ("cam0", "cam1", "cam2", "cam3")


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A tiny random network as safetensors + sidecar, and its ONNX export."""
    from mucaslam.nets.checkpoint import save_safetensors
    from mucaslam.nets.cnn import build_model
    from mucaslam.nets.export import ExportConfig, run

    torch.manual_seed(0)
    net = build_model("tiny-cnn", width=32, height=24, conv_channels=(4, 8), hidden=(8,)).eval()
    root = tmp_path_factory.mktemp("model")
    st = save_safetensors(net, root / "tiny.safetensors", training={"data": "none (test)"})
    onnx = run(ExportConfig(checkpoint=st, out=root / "tiny.onnx"))
    return st, onnx


def _image(seed: int, shape: tuple[int, ...] = (48, 64, 3)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.integers(0, 256, size=shape, dtype=np.uint8)


def _ref(cam: str, img: np.ndarray | None, t: int = 0) -> FrameRef | None:
    if img is None:
        return None
    return FrameRef(camera=cam, timestamp_ns=t, index=0, origin=f"mem:{cam}", loader=lambda: img)


def test_onnx_and_torch_backends_agree(tiny_model: tuple[Path, Path]) -> None:
    st, onnx = tiny_model
    images = [_image(i) for i in range(6)] + [_image(9, (30, 40))]  # one grey, different size
    by_onnx = Selector.load(onnx).score_images(images)
    by_torch = Selector.load(st, backend="torch").score_images(images)
    assert by_onnx.shape == (7,)
    assert np.all((by_onnx >= 0) & (by_onnx <= 1))  # P(good)
    np.testing.assert_allclose(by_onnx, by_torch, atol=1e-4)
    assert np.ptp(by_onnx) > 0  # different images, different scores
    assert Selector.load(onnx).backend.name.startswith("onnx")


def test_selector_on_framesets_with_gaps(tiny_model: tuple[Path, Path]) -> None:
    _, onnx = tiny_model
    sel = Selector.load(onnx, policy=PolicyConfig(policy=PolicyKind.TOP_K, k=2))
    imgs = {c: _image(i) for i, c in enumerate(CAMS)}
    full = sel.score_images([imgs[c] for c in CAMS])
    frames = {c: _ref(c, None if c in ("cam1", "cam2") else imgs[c]) for c in CAMS}
    gaps = FrameSet(index=3, timestamp_ns=10, frames=frames)
    choice = sel.choose(gaps)
    assert [s.camera for s in choice.scores] == list(CAMS)
    assert math.isnan(choice.scores[1].score) and math.isnan(choice.scores[2].score)
    # present cameras score the same as when scored in a full batch
    assert choice.scores[0].score == pytest.approx(float(full[0]), abs=1e-5)
    assert choice.scores[3].score == pytest.approx(float(full[3]), abs=1e-5)
    assert set(choice.chosen) == {"cam0", "cam3"} and (choice.index, choice.timestamp_ns) == (3, 10)
    # all missing: nothing chosen, no network call needed
    empty = sel.choose(FrameSet(index=4, timestamp_ns=20, frames=dict.fromkeys(CAMS)))
    assert empty.chosen == () and all(math.isnan(s.score) for s in empty.scores)
    # a plain mapping of images works too
    assert sel.choose({"a": imgs["cam0"], "b": None}).chosen == ("a",)


def test_stale_and_corrupt_frames_are_missing(tiny_model: tuple[Path, Path]) -> None:
    _, onnx = tiny_model
    sel = Selector.load(onnx, config=SelectorConfig(stale_ms=50.0))
    img = _image(1)

    def broken() -> np.ndarray:
        raise ImageDecodeError("truncated PNG")

    frames = {
        "fresh": _ref("fresh", img, t=1_000_000_000),
        "old": _ref("old", img, t=1_000_000_000 - 200_000_000),
        "bad": FrameRef("bad", 1_000_000_000, 0, "bad.png", broken),
    }
    choice = sel.choose(FrameSet(index=0, timestamp_ns=1_000_000_000, frames=frames))
    assert choice.chosen == ("fresh",)
    assert [math.isnan(s.score) for s in choice.scores] == [False, True, True]


def test_load_errors_name_the_problem(tmp_path: Path, tiny_model: tuple[Path, Path]) -> None:
    st, onnx = tiny_model
    with pytest.raises(SelectorError, match="does not exist"):
        Selector.load(tmp_path / "nope.onnx")
    with pytest.raises(SelectorError, match="onnx"):
        Selector.load(st, backend="onnx")
    with pytest.raises(SelectorError, match="unknown backend"):
        Selector.load(onnx, backend="tpu")
    lone = tmp_path / "lone.onnx"
    lone.write_bytes(onnx.read_bytes())
    with pytest.raises(SelectorError, match="sidecar"):
        Selector.load(lone)


def test_export_sidecar_records_parity_and_rerun_is_skipped(tiny_model: tuple[Path, Path]) -> None:
    import json

    from mucaslam.nets.export import ExportConfig, run

    st, onnx = tiny_model
    meta = json.loads(onnx.with_suffix(".json").read_text())
    assert meta["export"]["passed"] and meta["export"]["parity_max_abs_diff"] <= 1e-4
    assert meta["input"]["width"] == 32 and meta["head"] == "classify"
    before = onnx.stat().st_mtime_ns
    run(ExportConfig(checkpoint=st, out=onnx))
    assert onnx.stat().st_mtime_ns == before


def test_export_rerun_checks_content_not_times(tiny_model: tuple[Path, Path], tmp_path: Path) -> None:
    """A garbage .onnx with the old mtime, or new weights under the old name, are exported again."""
    import os
    import shutil

    from mucaslam.nets.export import ExportConfig, run

    st, _ = tiny_model
    src = shutil.copy(st, tmp_path / "m.safetensors")
    shutil.copy(st.with_suffix(".json"), tmp_path / "m.json")
    out = tmp_path / "m.onnx"
    run(ExportConfig(checkpoint=Path(src), out=out))
    good = out.read_bytes()
    before = out.stat()
    out.write_bytes(b"garbage")
    os.utime(out, ns=(before.st_atime_ns, before.st_mtime_ns))
    run(ExportConfig(checkpoint=Path(src), out=out))
    assert out.read_bytes() == good  # the edited output was noticed by content and rewritten
    net2 = __import__("mucaslam.nets.cnn", fromlist=["build_model"]).build_model(
        "tiny-cnn", width=32, height=24, conv_channels=(4, 8), hidden=(8,))
    torch.manual_seed(1)
    for p in net2.parameters():
        torch.nn.init.normal_(p)
    from mucaslam.nets.checkpoint import save_safetensors

    save_safetensors(net2.eval(), Path(src))
    run(ExportConfig(checkpoint=Path(src), out=out))
    assert out.read_bytes() != good  # other weights: exported again


def test_export_without_output_writes_beside_the_weights(tiny_model: tuple[Path, Path], tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    import shutil

    from mucaslam.cli.main import main

    st, _ = tiny_model
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    shutil.copy(st, run_dir / "model.safetensors")
    shutil.copy(st.with_suffix(".json"), run_dir / "model.json")
    monkeypatch.chdir(tmp_path)
    assert main(["export", str(run_dir)]) == 0
    assert (run_dir / "model.onnx").is_file() and not (tmp_path / "model.onnx").exists()
