"""Spatial soft-argmax and the keypoint coordinate convention shared by perception and its losses.

Keypoint coordinates (the convention every piece of `smc_agents.nets` uses):
- `x` runs along the width (image columns, OpenCV's `u`), `y` along the height (rows, `v`,
  downwards), both in [-1, 1] over the whole image: -1 is the left (top) *edge* of the first
  pixel, +1 the right (bottom) edge of the last one (`F.grid_sample(..., align_corners=False)`).
- So the centre of pixel column `j` of a `W`-wide map is at `x = (2 j + 1) / W - 1`: the corner
  pixel centres of a 64 x 64 image are at +-(1 - 1/64), and a soft-argmax never leaves that range.
- The convention does not depend on the resolution: a keypoint found on a 32 x 32 feature map
  names the same place of the 64 x 64 image it came from, and `pixels_to_keypoints` turns the
  labeled images' pixel centres (`smc_envs.datasets`: OpenCV, pixel centres at integers) into it.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


def pixel_centres(size: int, device: torch.device | None = None, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """(size,) keypoint coordinates of the pixel centres along one axis of a `size`-pixel map: (2 j + 1) / size - 1."""
    return (2.0 * torch.arange(size, device=device, dtype=dtype) + 1.0) / size - 1.0


def pixels_to_keypoints(uv: torch.Tensor, width: int, height: int) -> torch.Tensor:
    """Pixel coordinates (u, v) (..., 2) of a `width x height` image (OpenCV, centres at integers) -> keypoints (x, y) in [-1, 1]."""
    uv = torch.as_tensor(uv)
    scale = torch.tensor([width, height], dtype=uv.dtype if uv.is_floating_point() else torch.float32, device=uv.device)
    return (2.0 * uv + 1.0) / scale - 1.0


def keypoints_to_pixels(xy: torch.Tensor, width: int, height: int) -> torch.Tensor:
    """The inverse of `pixels_to_keypoints`: keypoints (x, y) (..., 2) -> pixel coordinates (u, v) of a `width x height` image."""
    xy = torch.as_tensor(xy)
    scale = torch.tensor([width, height], dtype=xy.dtype, device=xy.device)
    return ((xy + 1.0) * scale - 1.0) / 2.0


class SpatialSoftArgmax(nn.Module):
    """(N, C, H, W) feature maps -> (N, C, 2) expected keypoints (x, y), one per map (Levine et al. 2016, Finn et al. 2016).

    Each map goes through a softmax over its H * W positions of `features / temperature`; the keypoint
    is the expectation of the pixel-centre coordinates (see the module docstring) under that softmax.
    The temperature is positive, stored as its log, and learnable unless `learnable_temperature=False`.
    With `noise_std > 0`, training mode adds Gaussian noise of that standard deviation (keypoint units)
    to every keypoint (robomimic's regulariser; drawn from torch's global generator); evaluation mode never does.
    """

    def __init__(self, temperature: float = 1.0, learnable_temperature: bool = True, noise_std: float = 0.0) -> None:
        super().__init__()
        if not temperature > 0:
            raise ValueError(f"temperature must be > 0, got {temperature!r}")
        if not noise_std >= 0:
            raise ValueError(f"noise_std must be >= 0, got {noise_std!r}")
        log_temperature = torch.tensor(math.log(temperature))
        if learnable_temperature:
            self.log_temperature = nn.Parameter(log_temperature)
        else:
            self.register_buffer("log_temperature", log_temperature)
        self.noise_std = float(noise_std)

    @property
    def temperature(self) -> torch.Tensor:
        """The softmax temperature (a positive scalar tensor)."""
        return self.log_temperature.exp()

    def attention(self, features: torch.Tensor) -> torch.Tensor:
        """(N, C, H, W) softmax weights of each map over its positions (each map sums to 1)."""
        n, c, h, w = features.shape
        logits = features.reshape(n, c, h * w) / self.temperature
        return F.softmax(logits, dim=-1).reshape(n, c, h, w)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        if features.dim() != 4:
            raise ValueError(f"features must be (N, C, H, W), got shape {tuple(features.shape)}")
        _, _, h, w = features.shape
        weights = self.attention(features)
        xs = pixel_centres(w, features.device, features.dtype)
        ys = pixel_centres(h, features.device, features.dtype)
        x = (weights.sum(dim=2) * xs).sum(dim=-1)  # marginal over rows, then the expected column
        y = (weights.sum(dim=3) * ys).sum(dim=-1)
        points = torch.stack((x, y), dim=-1)
        if self.training and self.noise_std > 0:
            points = points + self.noise_std * torch.randn_like(points)
        return points

    def extra_repr(self) -> str:
        return f"temperature={self.temperature.item():.4g}, learnable={isinstance(self.log_temperature, nn.Parameter)}, noise_std={self.noise_std}"
