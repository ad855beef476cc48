"""smc_agents.nets: the spatial soft-argmax convention, the conv encoder, its pretraining losses, the trajectory VAE, the heads."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
import torch

from smc_agents.nets import (ConvEncoder, GaussianHead, SpatialDecoder, SpatialSoftArgmax, TrajectoryVAE, UnconditionalGaussian, beta_staircase,
                             box_masks, count_parameters, fit_trajectory_vae, gaussian_kl, images_to_tensor, keypoint_loss, keypoints_to_pixels,
                             labeled_keypoint_targets, pixels_to_keypoints, reconstruction_target)


@pytest.fixture(autouse=True)
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


# --- spatial soft-argmax and the keypoint convention ---------------------------------------------------------------

def test_gaussian_blob_gives_its_centre_in_keypoint_units():
    h, w, u0, v0, sigma = 48, 64, 10.0, 30.0, 1.5  # not square: a swapped x/y would show
    v, u = torch.meshgrid(torch.arange(h, dtype=torch.float64), torch.arange(w, dtype=torch.float64), indexing="ij")
    log_density = -((u - u0) ** 2 + (v - v0) ** 2) / (2 * sigma ** 2)  # softmax at temperature 1 is the normalised blob
    points = SpatialSoftArgmax(temperature=1.0)(log_density[None, None])
    expected = torch.tensor([(2 * u0 + 1) / w - 1, (2 * v0 + 1) / h - 1], dtype=torch.float64)
    assert points.shape == (1, 1, 2)
    assert torch.allclose(points[0, 0], expected, atol=1e-6)
    assert torch.allclose(points[0, 0], pixels_to_keypoints(torch.tensor([u0, v0], dtype=torch.float64), w, h))


@pytest.mark.parametrize("u, v", [(0, 0), (63, 0), (0, 47), (63, 47)])
def test_hot_corner_pixels_map_to_the_pixel_centre_values(u, v):
    h, w = 48, 64
    features = torch.zeros(1, 1, h, w)
    features[0, 0, v, u] = 1.0
    x, y = SpatialSoftArgmax(temperature=0.005, learnable_temperature=False)(features)[0, 0]
    assert math.isclose(x, (-1 if u == 0 else 1) * (1 - 1 / w), abs_tol=1e-5)  # +-(1 - 1/W): the corner pixel centres
    assert math.isclose(y, (-1 if v == 0 else 1) * (1 - 1 / h), abs_tol=1e-5)


def test_pixel_and_keypoint_conversions_invert_each_other():
    uv = torch.tensor([[0.0, 0.0], [63.0, 31.0], [-0.5, 31.5]])
    xy = pixels_to_keypoints(uv, 64, 32)
    assert torch.equal(xy[2], torch.tensor([-1.0, 1.0]))  # the left and the bottom edges of the image
    assert torch.allclose(keypoints_to_pixels(xy, 64, 32), uv)


def test_temperature_is_learnable_positive_and_gets_gradients():
    layer = SpatialSoftArgmax(temperature=0.5)
    assert math.isclose(float(layer.temperature.detach()), 0.5, rel_tol=1e-6)
    features = torch.randn(2, 3, 8, 8, generator=torch.Generator().manual_seed(0))
    layer(features)[..., 0].sum().backward()
    assert layer.log_temperature.grad is not None and float(layer.log_temperature.grad.abs()) > 0
    fixed = SpatialSoftArgmax(temperature=0.5, learnable_temperature=False)
    assert count_parameters(fixed) == 0 and "log_temperature" in fixed.state_dict()


def test_keypoint_noise_only_in_training_mode():
    layer = SpatialSoftArgmax(noise_std=0.1)
    features = torch.randn(4, 2, 8, 8, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        clean = layer.eval()(features)
        assert torch.equal(clean, layer(features))
        torch.manual_seed(0)
        noisy = layer.train()(features)
    assert 0.02 < float((noisy - clean).std()) < 0.3


# --- conv encoder, decoder, pretraining losses ---------------------------------------------------------------------

def test_encoder_shapes_from_uint8_and_float_images():
    torch.manual_seed(0)
    encoder = ConvEncoder()
    assert count_parameters(encoder) == 41153 and encoder.output_dim == 32  # (32, 32, 16) channels, 16 points, + temperature
    images = torch.randint(0, 256, (3, 64, 64, 3), dtype=torch.uint8, generator=torch.Generator().manual_seed(0))
    floats = images.permute(0, 3, 1, 2).float() / 255.0
    features = encoder(images)
    assert features.shape == (3, 32) and features.abs().max() < 1
    assert encoder.feature_maps(images).shape == (3, 16, 32, 32)
    assert encoder.keypoints(images).shape == (3, 16, 2)
    assert torch.allclose(encoder(floats), features)
    assert torch.equal(encoder(images.numpy()), features)
    with pytest.raises(ValueError, match="images must be"):
        encoder(images.permute(0, 3, 1, 2))  # uint8 channels-first: ambiguous, refused


def test_encoder_is_deterministic_given_a_seed():
    images = torch.randint(0, 256, (2, 64, 64, 3), dtype=torch.uint8, generator=torch.Generator().manual_seed(0))
    torch.manual_seed(3)
    a = ConvEncoder()(images)
    torch.manual_seed(3)
    b = ConvEncoder()(images)
    torch.manual_seed(4)
    c = ConvEncoder()(images)
    assert torch.equal(a, b) and not torch.allclose(a, c)


def square_images(n: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """uint8 (n, 64, 64, 3) grey images, each with one red 7 x 7 square, and the squares' centres as keypoints (n, 1, 2)."""
    uv = torch.randint(4, 60, (n, 2), generator=generator)
    images = torch.full((n, 64, 64, 3), 40, dtype=torch.uint8)
    for i, (u, v) in enumerate(uv.tolist()):
        images[i, v - 3:v + 4, u - 3:u + 4] = torch.tensor([220, 30, 30], dtype=torch.uint8)
    return images, pixels_to_keypoints(uv.float(), 64, 64)[:, None]


def test_keypoint_regression_localises_an_object():
    generator = torch.Generator().manual_seed(0)
    test_images, test_targets = square_images(32, generator)
    torch.manual_seed(0)
    encoder = ConvEncoder()
    optimiser = torch.optim.Adam(encoder.parameters(), lr=3e-3)
    with torch.no_grad():
        before = float(keypoint_loss(encoder.keypoints(test_images), test_targets).sqrt()) * 32  # RMS error in pixels
    for _ in range(15):
        images, targets = square_images(16, generator)
        loss = keypoint_loss(encoder.keypoints(images), targets)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    with torch.no_grad():
        after = float(keypoint_loss(encoder.keypoints(test_images), test_targets).sqrt()) * 32
    assert before > 10 and after < 2.5, (before, after)


def test_keypoint_loss_masks_and_assigns():
    points = torch.tensor([[[0.0, 0.0], [0.5, 0.5], [0.1, -0.1]]])
    targets = torch.tensor([[[0.1, -0.1], [0.9, 0.9]]])
    assert float(keypoint_loss(points, targets, assignment=[2, 0])) == pytest.approx(0.5 * 0.81 * 2)
    assert float(keypoint_loss(points, targets, torch.tensor([[True, False]]), assignment=[2, 0])) == 0.0
    assert float(keypoint_loss(points.flatten(1), targets, torch.tensor([[False, False]]))) == 0.0


def test_labeled_targets_from_the_data_set_convention():
    centres = np.array([[[31.5, 10.0], [-1.0, -1.0], [70.0, 5.0]]])  # in view; not seen (-1); off the image
    pixels = np.array([[12, 0, 3]])
    targets, valid = labeled_keypoint_targets(centres, pixels, 64, 64)
    assert torch.allclose(targets[0, 0], torch.tensor([0.0, 21 / 64 - 1]))
    assert valid.tolist() == [[True, False, False]]


def test_box_masks_and_reconstruction_target():
    boxes = np.array([[[10, 20, 19, 29], [-1, -1, -1, -1]]])  # pixels inclusive; the second object not seen
    masks = box_masks(boxes, np.array([[1, 0]]), num_classes=2, width=64, height=64, size=32)
    assert masks.shape == (1, 2, 32, 32) and float(masks[0, 0].sum()) == 0.0
    expected = torch.zeros(32, 32)
    expected[10:15, 5:10] = 1.0  # 2 x 2 image pixels per mask pixel
    assert torch.equal(masks[0, 1], expected)
    images = np.zeros((2, 64, 64, 3), dtype=np.uint8)
    images[:, :32] = 255  # top half white
    target = reconstruction_target(images, size=32)
    assert target.shape == (2, 1, 32, 32)
    assert torch.allclose(target[:, :, :16], torch.ones(1), atol=1e-3) and float(target[:, :, 16:].abs().max()) == 0.0


def test_spatial_autoencoder_on_real_labeled_images():
    from smc_envs.datasets import labeled_images

    data = labeled_images("SMC/Throw-v0", range(3), 0)
    torch.manual_seed(0)
    encoder, decoder = ConvEncoder(), SpatialDecoder(16, (1, 32, 32))
    assert images_to_tensor(data["labeled_images"]).shape == (3, 3, 64, 64)
    points = encoder.keypoints(data["labeled_images"])
    target = reconstruction_target(data["labeled_images"])
    assert decoder(points).shape == (3, 1, 32, 32) and 0 < decoder.loss(points, target).item() < 1
    centres, valid = labeled_keypoint_targets(data["labeled_centres"], data["labeled_pixels"], 64, 64)
    assert valid.any()
    loss = keypoint_loss(points, centres, valid) + decoder.loss(points, box_masks(data["labeled_boxes"], data["labeled_classes"], 3, 64, 64)[:, :1])
    loss.backward()
    assert encoder.points.weight.grad.abs().sum() > 0


# --- trajectory VAE ------------------------------------------------------------------------------------------------

def test_gaussian_kl_closed_form():
    assert float(gaussian_kl(torch.zeros(3, 5), torch.zeros(3, 5)).abs().max()) == 0.0
    mean, log_var = torch.tensor([1.0, 2.0]), torch.tensor([math.log(4.0), 0.0])
    expected = 0.5 * (4.0 + 1.0 - 1.0 - math.log(4.0)) + 0.5 * (0.0 + 4.0)
    assert float(gaussian_kl(mean, log_var)) == pytest.approx(expected)
    q = torch.distributions.Normal(mean, (0.5 * log_var).exp())
    p = torch.distributions.Normal(torch.zeros(2), torch.ones(2))
    assert float(gaussian_kl(mean, log_var)) == pytest.approx(float(torch.distributions.kl_divergence(q, p).sum()))


def test_beta_staircase():
    beta = beta_staircase(0.01, steps=4, epochs=8)
    assert [beta(e) for e in range(9)] == pytest.approx([0, 0, 0.0025, 0.0025, 0.005, 0.005, 0.0075, 0.0075, 0.01])


def smooth_family(n: int, seed: int) -> torch.Tensor:
    """(n, 20, 7) smooth trajectories from two parameters in [-1, 1] (within [-0.8, 0.8])."""
    p = torch.rand(n, 2, generator=torch.Generator().manual_seed(seed)) * 2 - 1
    t, d = torch.linspace(0, 1, 20)[:, None], torch.arange(7)[None]
    return (0.5 * p[:, 0, None, None] * torch.sin(math.pi * t * (1 + d / 7))
            + 0.3 * p[:, 1, None, None] * torch.cos(math.pi * t + d / 3))


def test_vae_loss_terms_are_the_documented_quantities():
    torch.manual_seed(0)
    vae = TrajectoryVAE(hidden=(32, 16))
    x = smooth_family(8, 0)
    vae.fit_normalisation(x)
    losses = vae.loss(x, beta=0.5, generator=torch.Generator().manual_seed(7))
    mean, log_var = vae.encode(x)
    z = mean + (0.5 * log_var).exp() * torch.randn(mean.shape, generator=torch.Generator().manual_seed(7))
    normalised = (x - x.mean(0)) / x.std(0, unbiased=False).clamp(min=1e-2)
    reconstruction = ((vae.decoder(z) - normalised.flatten(1)) ** 2).mean()  # per element, normalised units
    assert torch.allclose(losses["reconstruction"], reconstruction)
    assert torch.allclose(losses["kl"], gaussian_kl(mean, log_var).mean())
    assert torch.allclose(losses["total"], reconstruction + 0.5 * losses["kl"])


def test_vae_learns_a_two_parameter_family():
    x, held_out = smooth_family(200, 0), smooth_family(100, 1)
    torch.manual_seed(0)
    vae = TrajectoryVAE(hidden=(128, 64, 32))
    history = fit_trajectory_vae(vae, x, epochs=100, batch_size=50, lr=1e-3, seed=0)
    assert set(history) == {"total", "reconstruction", "kl", "beta", "rmse"} and len(history["rmse"]) == 100
    assert history["beta"][0] == 0.0 and history["beta"][-1] == pytest.approx(0.01 * 19 / 20)
    std = float(x.std())  # about 0.23 action units
    assert history["rmse"][0] > 0.5 * std
    assert vae.reconstruction_rmse(held_out) < 0.05, vae.reconstruction_rmse(held_out)
    samples = vae.sample(300, torch.Generator().manual_seed(0))
    assert samples.shape == (300, 20, 7) and float(samples.abs().max()) <= 1.0
    nearest = ((samples[:, None] - x[None]) ** 2).mean(dim=(-1, -2)).min(dim=1).values.sqrt()
    assert float(nearest.median()) < 0.06  # prior samples decode to trajectories of the family


def test_vae_fit_is_bit_identical_given_the_seed_and_normalisation_is_saved():
    x = smooth_family(40, 0)

    def fit(seed: int) -> TrajectoryVAE:
        torch.manual_seed(0)
        vae = TrajectoryVAE(hidden=(32, 16))
        fit_trajectory_vae(vae, x, epochs=5, batch_size=16, seed=seed)
        return vae

    a, b, c = fit(1), fit(1), fit(2)
    assert all(torch.equal(p, q) for p, q in zip(a.state_dict().values(), b.state_dict().values()))
    assert not all(torch.equal(p, q) for p, q in zip(a.parameters(), c.parameters()))
    buffer = io.BytesIO()
    torch.save(a.state_dict(), buffer)
    buffer.seek(0)
    state = torch.load(buffer, weights_only=True)
    assert torch.equal(state["data_std"], x.std(0, unbiased=False).clamp(min=1e-2))
    restored = TrajectoryVAE(hidden=(32, 16))
    restored.load_state_dict(state)
    z = torch.randn(4, 5, generator=torch.Generator().manual_seed(0))
    assert torch.equal(restored.decode(z), a.decode(z))


def test_decode_is_clipped_to_the_action_bounds():
    torch.manual_seed(0)
    vae = TrajectoryVAE(hidden=(8,))
    with torch.no_grad():
        vae.data_std.fill_(100.0)
    with torch.no_grad():
        decoded = vae.decode(torch.randn(16, 5))
    assert float(decoded.abs().max()) == 1.0
    with pytest.raises(ValueError, match=r"trajectories must be \(N, 20, 7\)"):
        vae.encode(torch.zeros(2, 7, 20))


# --- heads ---------------------------------------------------------------------------------------------------------

def test_gaussian_head_starts_at_the_prior_and_matches_normal():
    torch.manual_seed(0)
    head = GaussianHead(32, 5, hidden=(16,))
    assert count_parameters(head) == 32 * 16 + 16 + 16 * 5 + 5 + 5
    features, latents = torch.randn(4, 32), torch.randn(4, 5)
    distribution = head(features)
    assert distribution.batch_shape == (4,) and distribution.event_shape == (5,)
    assert torch.equal(distribution.mean, torch.zeros(4, 5)) and torch.equal(distribution.stddev, torch.ones(4, 5))
    expected = torch.distributions.Normal(torch.zeros(5), torch.ones(5)).log_prob(latents).sum(-1)
    assert torch.allclose(head.log_prob(features, latents), expected)
    assert torch.allclose(head.entropy(features), torch.full((4,), 2.5 * (1 + math.log(2 * math.pi))))


def test_state_dependent_std_and_unconditional_gaussian():
    torch.manual_seed(0)
    head = GaussianHead(3, 2, hidden=(), log_std_init=-1.0, state_dependent_std=True)
    assert count_parameters(head) == 3 * 4 + 4
    assert torch.allclose(head(torch.randn(5, 3)).stddev, torch.full((5, 2), math.exp(-1.0)))
    with torch.no_grad():
        head.out.bias[2:] = -50.0
    assert torch.allclose(head(torch.randn(1, 3)).stddev, torch.full((1, 2), math.exp(-5.0)))  # clamped at min_log_std
    gaussian = UnconditionalGaussian(5)
    assert count_parameters(gaussian) == 10
    distribution = gaussian(torch.zeros(7, 0))
    assert distribution.batch_shape == (7,) and distribution.event_shape == (5,)
