"""The perception super-layer: a small conv encoder to feature points, and what pretrains it.

- `ConvEncoder`: images -> feature points (N, 2 * num_points), GPS's `multi_modal_network_fp`
  layout (three 5 x 5 convolutions, the first with stride 2, ReLU) with robomimic's 1 x 1
  convolution to the keypoint maps and a spatial soft-argmax (learnable temperature).
- `SpatialDecoder`: the deep spatial autoencoder's decoder (Finn et al. 2016): feature points ->
  a small image, so the encoder can be pretrained to restore the task-relevant objects
  (thesis 4.4); targets from `reconstruction_target` (downsampled grayscale) or `box_masks`
  (one mask per labeled object class).
- `keypoint_loss` with `labeled_keypoint_targets`: supervised regression of chosen feature points
  to the labeled object centres (the localisation loss of thesis eq. 4.10).

Images: uint8 (N, H, W, 3) (what the tasks render and the data sets store) or float (N, 3, H, W)
in [0, 1]; `images_to_tensor` turns either into float (N, 3, H, W) in [0, 1], and the encoder
feeds its convolutions `2 * image - 1`. Keypoints follow `smc_agents.nets.spatial`'s convention.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from smc_agents.nets.spatial import SpatialSoftArgmax, pixel_centres, pixels_to_keypoints


def images_to_tensor(images: np.ndarray | torch.Tensor) -> torch.Tensor:
    """uint8 (N, H, W, 3) or float (N, 3, H, W) in [0, 1] (numpy or torch) -> float32 (N, 3, H, W) in [0, 1]."""
    images = torch.as_tensor(images)
    if images.dim() != 4:
        raise ValueError(f"images must be uint8 (N, H, W, 3) or float (N, 3, H, W), got shape {tuple(images.shape)}")
    if images.dtype == torch.uint8:
        if images.shape[-1] != 3:
            raise ValueError(f"uint8 images must be (N, H, W, 3), got shape {tuple(images.shape)}")
        return images.permute(0, 3, 1, 2).float() / 255.0
    if not images.is_floating_point() or images.shape[1] != 3:
        raise ValueError(f"images must be uint8 (N, H, W, 3) or float (N, 3, H, W), got {images.dtype} {tuple(images.shape)}")
    return images.float()


class ConvEncoder(nn.Module):
    """Images -> feature points (N, 2 * num_points), laid out (x_0, y_0, x_1, y_1, ...) in keypoint units.

    Three `kernel_size` convolutions with `channels` filters (the first with stride 2, all padded to
    keep the size, ReLU), a 1 x 1 convolution to `num_points` maps, `SpatialSoftArgmax`. A 64 x 64
    image gives 32 x 32 maps; the defaults (32, 32, 16 channels, 16 points) hold about 41k parameters.
    """

    def __init__(self, channels: Sequence[int] = (32, 32, 16), num_points: int = 16, kernel_size: int = 5, in_channels: int = 3,
                 temperature: float = 1.0, learnable_temperature: bool = True, noise_std: float = 0.0) -> None:
        super().__init__()
        if len(channels) < 1 or num_points < 1 or kernel_size % 2 != 1:
            raise ValueError(f"need >= 1 conv layer, num_points >= 1 and an odd kernel_size; got {channels!r}, {num_points!r}, {kernel_size!r}")
        layers: list[nn.Module] = []
        previous = in_channels
        for index, width in enumerate(channels):
            layers += [nn.Conv2d(previous, width, kernel_size, stride=2 if index == 0 else 1, padding=kernel_size // 2), nn.ReLU()]
            previous = width
        self.convs = nn.Sequential(*layers)
        self.points = nn.Conv2d(previous, num_points, 1)
        self.softargmax = SpatialSoftArgmax(temperature, learnable_temperature, noise_std)
        self.num_points = int(num_points)

    @property
    def output_dim(self) -> int:
        """Length of the feature vector: 2 * num_points."""
        return 2 * self.num_points

    def feature_maps(self, images: np.ndarray | torch.Tensor) -> torch.Tensor:
        """(N, num_points, h, w) maps the soft-argmax reads (h, w: the image size halved, rounded up)."""
        x = images_to_tensor(images).to(self.points.weight.device)
        return self.points(self.convs(2.0 * x - 1.0))

    def keypoints(self, images: np.ndarray | torch.Tensor) -> torch.Tensor:
        """(N, num_points, 2) feature points (x, y) in keypoint units."""
        return self.softargmax(self.feature_maps(images))

    def forward(self, images: np.ndarray | torch.Tensor) -> torch.Tensor:
        return self.keypoints(images).flatten(1)


class SpatialDecoder(nn.Module):
    """Feature points (N, 2K) or (N, K, 2) -> an image (N, C, H, W) in [0, 1] (sigmoid), Finn et al.'s decoder.

    Fully connected: `hidden` layers (ReLU; none by default: one linear map, as in the paper), then
    C * H * W outputs. `loss` is the mean squared error to a target in [0, 1].
    """

    def __init__(self, num_points: int, out_shape: Sequence[int] = (1, 32, 32), hidden: Sequence[int] = ()) -> None:
        super().__init__()
        if len(out_shape) != 3:
            raise ValueError(f"out_shape must be (C, H, W), got {out_shape!r}")
        self.out_shape = tuple(int(s) for s in out_shape)
        sizes = [2 * num_points, *hidden, int(np.prod(self.out_shape))]
        layers: list[nn.Module] = []
        for index in range(len(sizes) - 1):
            layers.append(nn.Linear(sizes[index], sizes[index + 1]))
            if index < len(sizes) - 2:
                layers.append(nn.ReLU())
        self.net = nn.Sequential(*layers)
        self.num_points = int(num_points)

    def logits(self, points: torch.Tensor) -> torch.Tensor:
        """(N, C, H, W) pre-sigmoid outputs."""
        return self.net(points.flatten(1)).reshape(-1, *self.out_shape)

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.logits(points))

    def loss(self, points: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Mean squared error between the decoded image and `target` (N, C, H, W) in [0, 1]."""
        return F.mse_loss(self(points), target)


def reconstruction_target(images: np.ndarray | torch.Tensor, size: int = 32, grayscale: bool = True) -> torch.Tensor:
    """The decoder's target: images (see `images_to_tensor`) area-downsampled to (N, 1 or 3, size, size) in [0, 1]."""
    x = images_to_tensor(images)
    if grayscale:
        x = (x * torch.tensor([0.299, 0.587, 0.114]).reshape(1, 3, 1, 1)).sum(dim=1, keepdim=True)
    return F.adaptive_avg_pool2d(x, size)


def box_masks(boxes: np.ndarray | torch.Tensor, classes: np.ndarray | torch.Tensor, num_classes: int, width: int, height: int,
              size: int = 32) -> torch.Tensor:
    """(N, num_classes, size, size) masks of the labeled objects, a target that restores only the task-relevant objects.

    `boxes` (N, M, 4) are `labeled_boxes` (u_min, v_min, u_max, v_max, pixels inclusive, -1 where not seen)
    of a `width x height` image, `classes` (N, M) the objects' classes. A mask pixel is 1 where its centre
    lies in a box of that class.
    """
    boxes = torch.as_tensor(boxes, dtype=torch.float32)
    classes = torch.as_tensor(classes, dtype=torch.long)
    u = (pixel_centres(size) + 1.0) * width / 2.0 - 0.5  # mask pixel centres in image pixels
    v = (pixel_centres(size) + 1.0) * height / 2.0 - 0.5
    seen = boxes[..., 0] >= 0
    inside_u = (u >= boxes[..., 0:1] - 0.5) & (u <= boxes[..., 2:3] + 0.5)  # (N, M, size)
    inside_v = (v >= boxes[..., 1:2] - 0.5) & (v <= boxes[..., 3:4] + 0.5)
    inside = (inside_v[..., :, None] & inside_u[..., None, :]) & seen[..., None, None]  # (N, M, size, size)
    one_hot = F.one_hot(classes.clamp(min=0), num_classes).to(torch.float32) * (classes >= 0)[..., None]  # (N, M, classes)
    masks = torch.einsum("nmc,nmhw->nchw", one_hot, inside.to(torch.float32))
    return masks.clamp(max=1.0)


def labeled_keypoint_targets(centres: np.ndarray | torch.Tensor, pixels: np.ndarray | torch.Tensor, width: int,
                             height: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Keypoint targets (N, M, 2) and their validity (N, M) from `labeled_centres` (u, v) and `labeled_pixels`.

    Valid: the object is seen (some visible pixels) and its centre projects inside the image.
    """
    centres = torch.as_tensor(centres, dtype=torch.float32)
    targets = pixels_to_keypoints(centres, width, height)
    valid = (torch.as_tensor(pixels) > 0) & (targets.abs() <= 1.0).all(dim=-1)
    return targets, valid


def keypoint_loss(points: torch.Tensor, targets: torch.Tensor, valid: torch.Tensor | None = None,
                  assignment: Sequence[int] | None = None) -> torch.Tensor:
    """Mean squared keypoint distance between feature points and labeled centres, over the valid pairs.

    `points` (N, K, 2) (or (N, 2K)) from the encoder, `targets` (N, M, 2) in keypoint units; object `m`
    is regressed by feature point `assignment[m]` (default: point m). Zero (with a graph) if none is valid.
    """
    if points.dim() == 2:
        points = points.reshape(points.shape[0], -1, 2)
    m = targets.shape[1]
    index = torch.as_tensor(list(range(m)) if assignment is None else list(assignment), dtype=torch.long, device=points.device)
    if index.numel() != m:
        raise ValueError(f"assignment needs one point index per labeled object ({m}), got {len(index)}")
    squared = ((points[:, index] - targets.to(points)) ** 2).sum(dim=-1)  # (N, M)
    if valid is None:
        return squared.mean()
    weights = valid.to(squared)
    return (squared * weights).sum() / weights.sum().clamp(min=1.0)


class LabeledImageSet:
    """A data set's labeled images (`smc_envs.datasets.labeled_images`) with the targets of the auxiliary vision losses.

    - detection: the `SpatialDecoder` restores, from the feature points, one mask per object class
      (`box_masks`): where each class is in the image (thesis eq. 4.11's L_det, as a squared error);
    - localisation: feature point m regresses the centre of labeled object m (`keypoint_loss`, L_loc).
    """

    def __init__(self, data: dict[str, np.ndarray], num_classes: int | None = None, mask_size: int = 32) -> None:
        self.images = data["labeled_images"]
        classes = data["labeled_classes"]
        height, width = self.images.shape[1:3]
        self.num_classes = int(classes.max()) + 1 if num_classes is None else int(num_classes)
        if int(classes.max()) >= self.num_classes:
            raise ValueError(f"num_classes={num_classes!r} is too few: the images label classes up to {int(classes.max())}")
        self.targets, self.valid = labeled_keypoint_targets(data["labeled_centres"], data["labeled_pixels"], width, height)
        self.masks = box_masks(data["labeled_boxes"], classes, self.num_classes, width, height, size=mask_size)

    def __len__(self) -> int:
        return int(self.images.shape[0])

    @property
    def num_objects(self) -> int:
        """Labeled objects per image (feature points 0 .. num_objects - 1 are tied to them)."""
        return int(self.targets.shape[1])

    def losses(self, points: torch.Tensor, decoder: SpatialDecoder, index: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(detection, localisation) losses of the feature points `points` of the images `index`."""
        device = points.device
        localisation = keypoint_loss(points, self.targets[index].to(device), self.valid[index].to(device))
        return decoder.loss(points, self.masks[index].to(device)), localisation
