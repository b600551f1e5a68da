"""``corner`` backbone: a learned corner counter — fixed structure-tensor filters, then a few learned layers.

ORB's good features are FAST corners that survive matching, so a frame's count is mostly *how many
strong, well-spread corners it has, and how sharp they are*. A generic CNN has to discover corner
detection from a few synthetic buildings and then overfits their textures; here the first stage is fixed
(Sobel gradients, the smoothed structure tensor, its smaller eigenvalue = Shi-Tomasi corner strength, and
its trace = edge energy, on log scales) at two resolutions, and only the per-pixel nonlinearities that
turn responses into soft counts, a 3x3 layer, and global average pooling are learned.
``(B, 1, H, W)`` normalised grey -> ``(B, 2 * channels)`` features. Exports to ONNX (Conv, Mul, Sqrt, Log).
"""

from __future__ import annotations

import torch
from torch import nn


class _Responses(nn.Module):
    """``(B, 1, H, W)`` -> ``(B, 2, H, W)``: log(1 + k * lambda_min), log(1 + k * trace) of the structure tensor."""

    grad: torch.Tensor
    smooth: torch.Tensor

    def __init__(self) -> None:
        super().__init__()
        sobel = torch.tensor([[-1.0, 0.0, 1.0], [-2.0, 0.0, 2.0], [-1.0, 0.0, 1.0]]) / 8.0
        self.register_buffer("grad", torch.stack([sobel, sobel.t()])[:, None])  # (2, 1, 3, 3)
        g = torch.tensor([1.0, 2.0, 1.0])
        box = (g[:, None] * g[None, :]) / 16.0
        self.register_buffer("smooth", box.expand(3, 1, 3, 3).clone())  # depthwise

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        d = nn.functional.conv2d(x, self.grad, padding=1)
        ix, iy = d[:, 0:1], d[:, 1:2]
        s = nn.functional.conv2d(torch.cat([ix * ix, iy * iy, ix * iy], 1), self.smooth, padding=1, groups=3)
        sxx, syy, sxy = s[:, 0:1], s[:, 1:2], s[:, 2:3]
        tr = sxx + syy
        disc = torch.sqrt((sxx - syy) * (sxx - syy) + 4.0 * sxy * sxy + 1e-12)
        lam_min = torch.clamp(0.5 * (tr - disc), min=0.0)
        return torch.cat([torch.log1p(100.0 * lam_min), torch.log1p(10.0 * tr)], 1)


class _Counter(nn.Module):
    def __init__(self, channels: int, kernel: int = 3) -> None:
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(2, channels, 1), nn.ReLU(inplace=True),
            nn.Conv2d(channels, channels, kernel, padding=kernel // 2), nn.ReLU(inplace=True),
            nn.Conv2d(channels, channels, 1), nn.ReLU(inplace=True),
            nn.AdaptiveAvgPool2d(1), nn.Flatten(),
        )

    def forward(self, r: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.body(r)
        return out


class CornerNet(nn.Module):
    """Full and half resolution corner responses, counted by small learned layers.

    ``fine_kernel=1`` makes the full-resolution counter per-pixel only (a learned histogram of corner and
    edge strengths), which is most of the speed: ONNX Runtime is slow on few-channel 3x3 convolutions.
    """

    def __init__(self, channels: int = 16, fine_kernel: int = 3) -> None:
        super().__init__()
        self.responses = _Responses()
        self.fine = _Counter(channels, fine_kernel)
        self.coarse = _Counter(channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        fine = self.fine(self.responses(x))
        coarse = self.coarse(self.responses(nn.functional.avg_pool2d(x, 2)))
        return torch.cat([fine, coarse], 1)
