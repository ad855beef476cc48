"""Torch pieces shared by the deep agents (the deep predictive policy, EM guided RL).

- `spatial`: `SpatialSoftArgmax` and the keypoint convention (x along the width, y along the height,
  [-1, 1] over the image's edges, pixel centres at (2 j + 1) / size - 1), `pixels_to_keypoints`.
- `perception`: `ConvEncoder` (images -> feature points), `SpatialDecoder` and its targets
  (`reconstruction_target`, `box_masks`), `keypoint_loss` with `labeled_keypoint_targets`.
- `vae`: `TrajectoryVAE` (the motor-trajectory super-layer), `fit_trajectory_vae`, `gaussian_kl`, `beta_staircase`.
- `heads`: `GaussianHead`, `PolynomialGaussianHead`, `UnconditionalGaussian` (the policy super-layer), `polynomial_design`,
  `count_parameters`.

The bandit policy search that trains the heads lives in `smc_agents.policy_search`.
"""

from smc_agents.nets.heads import GaussianHead, GaussianPolicy, PolynomialGaussianHead, UnconditionalGaussian, count_parameters, polynomial_design
from smc_agents.nets.perception import (ConvEncoder, SpatialDecoder, box_masks, images_to_tensor, keypoint_loss, labeled_keypoint_targets,
                                        reconstruction_target)
from smc_agents.nets.spatial import SpatialSoftArgmax, keypoints_to_pixels, pixel_centres, pixels_to_keypoints
from smc_agents.nets.vae import TrajectoryVAE, beta_staircase, fit_trajectory_vae, gaussian_kl

__all__ = [
    "ConvEncoder", "GaussianHead", "GaussianPolicy", "PolynomialGaussianHead", "SpatialDecoder", "SpatialSoftArgmax", "TrajectoryVAE", "UnconditionalGaussian",
    "beta_staircase", "box_masks", "count_parameters", "fit_trajectory_vae", "gaussian_kl", "images_to_tensor", "keypoint_loss",
    "keypoints_to_pixels", "labeled_keypoint_targets", "pixel_centres", "pixels_to_keypoints", "polynomial_design", "reconstruction_target",
]
