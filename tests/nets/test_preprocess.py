import numpy as np
import pytest

from mucaslam.core.errors import ModelError
from mucaslam.nets.preprocess import ColorMode, PreprocessConfig, normalise, preprocess, resize_frame


def test_rgb_shape_order_and_normalisation():
    cfg = PreprocessConfig(width=10, height=8, mean=(0.5, 0.5, 0.5), std=(0.5, 0.25, 0.125))
    bgr = np.zeros((12, 16, 3), np.uint8)
    bgr[..., 0] = 255  # blue
    x = preprocess([bgr, bgr], cfg)
    assert x.shape == (2, 3, 8, 10) and x.dtype == np.float32
    # RGB order: channel 2 is blue = 255 -> (1 - 0.5) / 0.125 = 4; red/green are 0 -> -0.5/std
    np.testing.assert_allclose(x[0, 2], 4.0, atol=1e-6)
    np.testing.assert_allclose(x[0, 0], -1.0, atol=1e-6)
    np.testing.assert_allclose(x[0, 1], -2.0, atol=1e-6)


def test_grey_input_from_grey_and_bgr_agree():
    cfg = PreprocessConfig(width=16, height=12, color=ColorMode.GREY, mean=(0.0,), std=(1.0,))
    grey = np.random.default_rng(0).integers(0, 256, (48, 64), dtype=np.uint8)
    bgr = np.repeat(grey[:, :, None], 3, axis=2)
    a, b = resize_frame(grey, cfg), resize_frame(bgr, cfg)
    assert a.shape == (12, 16, 1)
    assert np.abs(a.astype(int) - b.astype(int)).max() <= 1
    x = normalise(a[None], cfg)
    np.testing.assert_allclose(x[0, 0], a[:, :, 0] / 255.0, atol=1e-6)


def test_empty_batch_and_bad_inputs():
    cfg = PreprocessConfig(width=16, height=12)
    assert preprocess([], cfg).shape == (0, 3, 12, 16)
    with pytest.raises(ModelError):
        resize_frame(np.zeros((4, 4), np.float32), cfg)  # type: ignore[arg-type]
    with pytest.raises(ModelError):
        PreprocessConfig(color=ColorMode.GREY)  # 3 ImageNet means for 1 channel
