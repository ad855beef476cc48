"""VisualForwardModel: how the robot's own gaze shifts move its image (thesis paper A, RO-MAN 2014).

A sensorimotor contingency in its plainest form: for a gaze shift `c` (the motor command),
a pixel at image position `p` moves by `d = f(p, c)`. The model learns `f` with the shared
exact GP core (`smc_agents.gp.ExactGP`, one SE-ARD GP per displacement component, inputs
`(u, v, c_1 .. c_k)`) from the robot's own experience: pairs of images taken before and after
a gaze shift, turned into samples by OpenCV feature matches (`smc_envs.vision.match_flow_samples`:
ORB keypoints, Lowe's ratio test, a RANSAC homography filter). The data manager
(`smc_agents.gp.IncrementalGPDataset`) keeps the training set small and current with the
thesis's add / replace / forget rules; the adapt rule is off by default (`adapt_threshold`),
because here a surprising sample is far more often a wrong match than a changed head, and
samples the model already predicts with confidence but that miss by more than `outlier_pixels`
and `outlier_sd` standard deviations are counted and dropped as mismatches. Hyperparameters are
refitted by marginal likelihood every `refit_every` accepted samples (warm-started).

What the model is used for, each a method:
- `predict_flow(command)`: where every pixel goes for a planned gaze shift (the dense field);
- `external_motion(image_a, image_b, command)`: the pixels whose change the model did not
  predict (warp the first image by the predicted flow and compare with the second): motion
  caused by the world, not by the gaze shift;
- `saccade(point)`: the gaze shift that brings an image point to the fovea (the image centre),
  by inverting the model with Gauss-Newton steps on its analytic input gradients: this solves
  `SMC/GazeForwardModelBandit-v0` from the image alone.
Inputs and outputs are in the images' own pixel coordinates. With `retina=True` the images
are retinal (log-polar, `smc_envs.vision.LogPolarRetina`, as `SMC/GazeForwardModel-v0` gives
them with `retina=True`): the retina is a fixed, known warp, so the model maps each match back
to plain coordinates, learns the motor part there, and maps its predictions through the warp
(retinal displacements are then (d rho, d phi), the angle the short way round). Learning the
retinal displacement directly fails near the fovea, where the warp stretches a few pixels over
many columns: matches are rare there and the displacements huge. The retinal samples are the
weak part (`benchmarks/visual_forward_model.py --matches`): after the RANSAC filter about half of
the ORB matches between retinal images are more than 1 pixel off the true displacement, against
a tenth between plain images, so the retinal flow error stays above the plain one.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from smc_agents.gp import ExactGP, IncrementalGPDataset

FIRST_FIT_POINTS, FIRST_FIT_COMMANDS = 50, 5  # the first hyperparameter fit: this many samples from this many gaze shifts


class VisualForwardModel:
    """GP forward model of self-induced image motion: (pixel position, motor command) -> displacement.

    Args:
        width: image width in pixels (the fovea is the image centre, ((width-1)/2, (height-1)/2)).
        height: image height in pixels.
        command_dim: number of motor command values (2 for a pan-tilt gaze shift).
        max_points: the data manager's cap on stored samples.
        samples_per_shift: the most feature matches `observe` uses from one gaze shift.
        refit_every: refit the hyperparameters after this many accepted samples.
        outlier_pixels: a sample whose error exceeds this many pixels and `outlier_sd` predictive
            standard deviations, once the model is fitted, is a mismatch and is dropped.
        outlier_sd: the standard-deviation part of that test.
        adapt_threshold: the data manager's adapt rule (inf: off, see above).
        retina: the images are retinal (log-polar about the image centre, OpenCV's warpPolar, the corners kept).
        seed: seeds the hyperparameter fits' restarts.
    """

    def __init__(self, width: int = 64, height: int = 64, command_dim: int = 2, max_points: int = 400, samples_per_shift: int = 20,
                 refit_every: int = 100,
                 outlier_pixels: float = 2.0, outlier_sd: float = 4.0, adapt_threshold: float = float("inf"),
                 retina: bool = False, seed: int = 0) -> None:
        if not (isinstance(width, (int, np.integer)) and width >= 2 and isinstance(height, (int, np.integer)) and height >= 2):
            raise ValueError(f"width and height must be integers >= 2, got {width!r} x {height!r}")
        if not (isinstance(command_dim, (int, np.integer)) and command_dim >= 1):
            raise ValueError(f"command_dim must be an integer >= 1, got {command_dim!r}")
        if not (isinstance(refit_every, (int, np.integer)) and refit_every >= 1):
            raise ValueError(f"refit_every must be an integer >= 1, got {refit_every!r}")
        self.width, self.height, self.command_dim = int(width), int(height), int(command_dim)
        self.refit_every = int(refit_every)
        if not (isinstance(samples_per_shift, (int, np.integer)) and samples_per_shift >= 1):
            raise ValueError(f"samples_per_shift must be an integer >= 1, got {samples_per_shift!r}")
        self.samples_per_shift = int(samples_per_shift)
        self.outlier_pixels, self.outlier_sd = float(outlier_pixels), float(outlier_sd)
        from smc_envs.vision import LogPolarRetina  # the camera tasks' retina (smc_envs <- smc_agents)

        self.retina = LogPolarRetina(self.width, self.height) if retina else None
        self.seed = int(seed)
        self.gp = ExactGP(2 + self.command_dim, 2)
        self.data = IncrementalGPDataset(self.gp, max_points=max_points, adapt_threshold=adapt_threshold)
        self._rng = np.random.default_rng(seed)
        self._since_fit = 0
        self._fitted = False
        self.counts = {"accepted": 0, "mismatches": 0}

    @property
    def fovea(self) -> np.ndarray:
        return np.array([(self.width - 1) / 2.0, (self.height - 1) / 2.0])

    @property
    def n_points(self) -> int:
        return self.gp.n_points

    # ---- learning -------------------------------------------------------------------------
    def observe(self, image_a: np.ndarray, image_b: np.ndarray, command: Any, **match_kwargs: Any) -> int:
        """Learn from one gaze shift: the images before and after it and its command. Returns the samples accepted.

        At most `samples_per_shift` of the shift's matches are used, drawn at random (seeded):
        neighbouring matches of one shift say nearly the same, and each sample costs a data-manager decision.
        """
        from smc_envs.vision import match_flow_samples  # the data source lives with the envs (smc_envs <- smc_agents)

        samples = match_flow_samples(image_a, image_b, command, retina=self.retina, **match_kwargs)
        keep = np.arange(len(samples.points))
        if len(keep) > self.samples_per_shift:
            keep = np.sort(self._rng.choice(len(keep), size=self.samples_per_shift, replace=False))
        points, moved = samples.points[keep], samples.points[keep] + samples.displacements[keep]
        if self.retina is not None:  # learn in plain coordinates (see the module docstring)
            points, moved = self.retina.from_retina(points), self.retina.from_retina(moved)
        inputs = np.concatenate((points, samples.inputs[keep, 2:]), axis=1)
        return self.add_samples(inputs, moved - points)

    def add_samples(self, inputs: np.ndarray, displacements: np.ndarray) -> int:
        """Learn from samples `(u, v, command...) -> (du, dv)` in plain pixel coordinates; returns how many were accepted."""
        inputs = np.asarray(inputs, dtype=np.float64).reshape(-1, 2 + self.command_dim)
        displacements = np.asarray(displacements, dtype=np.float64).reshape(-1, 2)
        accepted = 0
        for x, y in zip(inputs, displacements):
            if self._is_mismatch(x, y):
                self.counts["mismatches"] += 1
                continue
            self.data.update(x, y)
            accepted += 1
            self._since_fit += 1
            if self._since_fit >= self.refit_every or (not self._fitted and self._enough_for_first_fit()):
                self.refit()
        self.counts["accepted"] += accepted
        return accepted

    def _enough_for_first_fit(self) -> bool:
        """Enough samples from enough different commands: one image pair has one command, and a lengthscale needs spread."""
        return self.gp.n_points >= FIRST_FIT_POINTS and len(np.unique(self.gp.X[:, 2:], axis=0)) >= FIRST_FIT_COMMANDS

    def _is_mismatch(self, x: np.ndarray, y: np.ndarray) -> bool:
        if not self._fitted:
            return False
        mean, var = self.gp.predict(x[None, :], include_noise=True)
        error = np.abs(y - mean[0])
        return bool(np.any((error > self.outlier_pixels) & (error > self.outlier_sd * np.sqrt(var[0]))))

    def refit(self) -> None:
        """Refit the hyperparameters by marginal likelihood on the stored samples (warm start after the first fit)."""
        first = not self._fitted
        self.gp.fit(self.gp.X, self.gp.Y, n_restarts=1 if first else 0, rng=self._rng, init_from_data=first)
        self._fitted = True
        self._since_fit = 0

    def wrap(self, displacements: np.ndarray) -> np.ndarray:
        """Displacements in the images' coordinates taken the short way round (retinal: the angle; plain: unchanged)."""
        return displacements if self.retina is None else self.retina.wrap_angle(displacements)

    # ---- prediction ------------------------------------------------------------------------
    def _require_data(self) -> None:
        if self.gp.n_points == 0:
            raise RuntimeError("VisualForwardModel has no samples yet: call observe() or add_samples() first")

    def _inputs(self, points: np.ndarray, command: Any) -> np.ndarray:
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        command = np.asarray(command, dtype=np.float64).reshape(-1)
        if command.shape != (self.command_dim,):
            raise ValueError(f"command must have {self.command_dim} values, got shape {command.shape}")
        return np.concatenate((points, np.broadcast_to(command, (len(points), self.command_dim))), axis=1)

    def predict(self, points: np.ndarray, command: Any) -> tuple[np.ndarray, np.ndarray]:
        """Predicted displacement (N, 2) of plain-image points (N, 2) for a gaze shift, and its variance (N, 2)."""
        self._require_data()
        return self.gp.predict(self._inputs(points, command))

    def predict_flow(self, command: Any) -> np.ndarray:
        """The predicted displacement of every pixel of the image, (height, width, 2), for a gaze shift `command`.

        Retinal with `retina=True`: each retinal pixel's plain source moved by the model, mapped back.
        """
        v, u = np.mgrid[0:self.height, 0:self.width].astype(np.float64)
        pixels = np.stack((u.ravel(), v.ravel()), axis=1)
        points = pixels if self.retina is None else self.retina.from_retina(pixels)
        mean, _ = self.predict(points, command)
        if self.retina is None:
            return mean.reshape(self.height, self.width, 2)
        return self.wrap(self.retina.to_retina(points + mean) - pixels).reshape(self.height, self.width, 2)

    def external_motion(self, image_a: np.ndarray, image_b: np.ndarray, command: Any, threshold: float = 40.0,
                        flow: np.ndarray | None = None) -> np.ndarray:
        """Pixels of `image_b` whose change the model did not predict: bool (height, width).

        The first image is moved by the predicted flow (each pixel of the second image looks up
        the first, bilinearly, where the flow says it came from: `smc_envs.vision.flow_sources`); a pixel is
        flagged where a colour channel differs from the second image by more than `threshold`
        (0-255), after a 3x3 opening that removes single-pixel edge noise. `flow` may pass a
        flow predicted earlier for the same command.
        """
        import cv2

        from smc_envs.vision import flow_sources

        flow = self.predict_flow(command) if flow is None else flow
        source_u, source_v = flow_sources(flow, angle_period=None if self.retina is None else self.height)
        predicted = cv2.remap(np.asarray(image_a), source_u, source_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        difference = np.abs(predicted.astype(np.int16) - np.asarray(image_b).astype(np.int16))
        changed = (difference.max(axis=-1) if difference.ndim == 3 else difference) > threshold
        opened = cv2.morphologyEx(changed.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
        inside = (source_u >= 0) & (source_u <= self.width - 1) & (source_v >= 0) & (source_v <= self.height - 1)
        return opened.astype(bool) & inside  # pixels that came from outside the first image are unknown, not flagged

    def saccade(self, point: Any, bounds: tuple[float, float] = (-1.0, 1.0), iterations: int = 20) -> np.ndarray:
        """The command that moves image point `point` (u, v; retinal with `retina=True`) to the fovea.

        Solves `p + f(p, c) = fovea` for `c` within `bounds` (p the plain position), from
        `c = 0`, by damped Gauss-Newton steps with the GP's analytic gradient of the mean with
        respect to the command.
        """
        self._require_data()
        point = np.asarray(point, dtype=np.float64).reshape(2)
        if self.retina is not None:
            point = self.retina.from_retina(point)
        command = np.zeros(self.command_dim)
        for _ in range(iterations):
            mean, gradient = self.gp.predict_mean_with_grad(self._inputs(point, command))
            residual = point + mean[0] - self.fovea
            jacobian = gradient[0][:, 2:]  # d displacement / d command, (2, command_dim)
            step = np.linalg.solve(jacobian.T @ jacobian + 1e-6 * np.eye(self.command_dim), jacobian.T @ residual)
            command = np.clip(command - step, *bounds)
            if np.linalg.norm(step) < 1e-6:
                break
        return command

    # ---- persistence ---------------------------------------------------------------------------
    def save(self, path: str) -> None:
        """Arrays and a JSON header in one .npz (no pickle), the GP factors included: a loaded model predicts bit for bit alike."""
        settings = {"width": self.width, "height": self.height, "command_dim": self.command_dim,
                    "max_points": self.data.max_points, "samples_per_shift": self.samples_per_shift, "refit_every": self.refit_every, "outlier_pixels": self.outlier_pixels,
                    "outlier_sd": self.outlier_sd, "adapt_threshold": self.data.adapt_threshold,
                    "retina": self.retina is not None, "seed": self.seed}
        header = {"settings": settings, "counts": self.counts, "since_fit": self._since_fit, "fitted": self._fitted,
                  "rng": self._rng.bit_generator.state}
        arrays = {f"data_{key}": np.asarray(value) for key, value in self.data.state_dict(include_factors=True).items()}
        np.savez(path if path.endswith(".npz") else path + ".npz", header=np.array(json.dumps(header, default=int)), **arrays)

    @classmethod
    def load(cls, path: str) -> "VisualForwardModel":
        with np.load(path if path.endswith(".npz") else path + ".npz", allow_pickle=False) as stored:
            header = json.loads(str(stored["header"]))
            state = {key[5:]: stored[key] for key in stored.files if key.startswith("data_")}
        model = cls(**header["settings"])
        model.data.load_state_dict(state)
        model.gp = model.data.gp
        model.counts = dict(header["counts"])
        model._since_fit, model._fitted = int(header["since_fit"]), bool(header["fitted"])
        model._rng.bit_generator.state = header["rng"]
        return model
