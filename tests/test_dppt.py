"""smc_agents.DeepPredictivePolicy: the pipeline runs, predicts whole trajectories, saves without pickle, is seeded, learns."""

from __future__ import annotations

import json
import os

import gymnasium as gym
import numpy as np
import pytest
import torch

import smc_envs  # noqa: F401  (registers the SMC/ ids)
from smc_agents.dppt import DeepPredictivePolicy

TINY = dict(n_trajectories=60, n_labeled=40, vae_epochs=5, perception_epochs=2, vae_hidden=(32, 16), perception_channels=(8, 8, 4),
            num_points=4)


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory) -> str:
    return str(tmp_path_factory.mktemp("dppt_data"))


def make_agent(data_dir: str, seed: int = 0, **kwargs) -> DeepPredictivePolicy:
    env = gym.make("SMC/ThrowBandit-v0", reward_mode="qualitative")
    return DeepPredictivePolicy(env, data_dir=data_dir, seed=seed, **{**TINY, **kwargs})


def policy_parameters(agent: DeepPredictivePolicy) -> list[torch.Tensor]:
    return [p.detach().clone() for p in agent.policy_head.parameters()]


def test_pretraining_freezes_the_super_layers_and_the_policy_is_tiny(data_dir):
    torch.set_num_threads(1)
    agent = make_agent(data_dir)
    agent.pretrain()
    assert agent.is_pretrained and set(agent.pretraining_seconds) == {"data", "behaviour", "perception"}
    assert not any(p.requires_grad for p in agent.vae.parameters()) and not any(p.requires_grad for p in agent.encoder.parameters())
    counts = agent.parameter_counts
    assert counts["policy"] == 6 * 5 + 5  # quadratic in the target's feature point (u, v, u^2, uv, v^2, 1) to the 5-D latent, and the log-std
    observation, _ = gym.make("SMC/ThrowBandit-v0").reset(seed=0)
    assert agent.features(observation[None]).shape == (1, 2)
    assert make_agent(data_dir, policy_points=None).features(observation[None]).shape == (1, 8)  # all 4 points
    full = DeepPredictivePolicy(gym.make("SMC/ThrowBandit-v0"), data_dir=data_dir, _init_setup_model=True)  # the default sizes
    assert full.parameter_counts["policy"] < 0.01 * sum(full.parameter_counts.values())


@pytest.mark.parametrize("search", ["rwr", "reps", "model"])
def test_learn_predict_save_load_and_evaluation_leaves_training_alone(data_dir, tmp_path, search):
    torch.set_num_threads(1)
    straight = make_agent(data_dir, search=search)
    straight.learn(30)
    split = make_agent(data_dir, search=search)
    split.learn(15)
    observation, _ = gym.make("SMC/ThrowBandit-v0").reset(seed=3)
    for _ in range(3):  # evaluation in the middle of training
        trajectory, _ = split.predict(observation)
    assert trajectory.shape == (20, 7) and trajectory.dtype == np.float32 and np.abs(trajectory).max() <= 1.0
    split.learn(15, reset_num_timesteps=False)
    assert split.num_timesteps == straight.num_timesteps == 30
    for a, b in zip(policy_parameters(straight), policy_parameters(split)):
        assert torch.equal(a, b)
    straight.save(str(tmp_path / "agent"))
    loaded = DeepPredictivePolicy.load(str(tmp_path / "agent"), env=gym.make("SMC/ThrowBandit-v0", reward_mode="qualitative"))
    assert loaded.search == search and type(loaded.searcher) is type(straight.searcher)
    np.testing.assert_array_equal(loaded.predict(observation, deterministic=True)[0], straight.predict(observation, deterministic=True)[0])
    np.testing.assert_array_equal(loaded.predict(observation)[0], straight.predict(observation)[0])  # the generators continue alike
    for agent in (loaded, straight):  # the same next episodes for both (the env's state is not the agent's to save)
        agent.env.seed(123)
        agent.learn(10)
    for a, b in zip(policy_parameters(straight), policy_parameters(loaded)):
        assert torch.equal(a, b)


def test_pretrained_artefacts_are_reused_and_checked(data_dir, tmp_path):
    torch.set_num_threads(1)
    first = make_agent(data_dir).pretrain()
    first.save_pretrained(str(tmp_path / "pretrained.pt"))
    second = make_agent(data_dir, pretrained=str(tmp_path / "pretrained.pt"))
    assert second.is_pretrained
    observation, _ = gym.make("SMC/ThrowBandit-v0").reset(seed=1)
    torch.testing.assert_close(second.features(observation[None]), first.features(observation[None]), rtol=0, atol=0)
    with pytest.raises(ValueError, match="was pretrained with"):
        make_agent(data_dir, latent_dim=3, pretrained=str(tmp_path / "pretrained.pt"))


def test_bad_arguments_are_refused():
    env = gym.make("SMC/ThrowBandit-v0")
    with pytest.raises(ValueError, match="perception='eyes' is not accepted; accepted values: \\('image', 'state'\\)"):
        DeepPredictivePolicy(env, perception="eyes")
    with pytest.raises(ValueError, match="behaviour"):
        DeepPredictivePolicy(env, behaviour="dance")
    with pytest.raises(ValueError, match="bandit env"):
        DeepPredictivePolicy(gym.make("SMC/Throw-v0"))
    with pytest.raises(ValueError, match="perception='state' needs a 1-D state"):
        DeepPredictivePolicy(env, perception="state")
    with pytest.raises(ValueError, match="device"):
        DeepPredictivePolicy(env, device="tpu")
    with pytest.raises(ValueError, match="policy_points must be None or from 1 to num_points"):
        DeepPredictivePolicy(env, policy_points=17)
    with pytest.raises(ValueError, match="search='cma' is not accepted; accepted values: \\('rwr', 'reps', 'model', 'ppo'\\)"):
        DeepPredictivePolicy(env, search="cma")
    with pytest.raises(ValueError, match="reps_epsilon must be > 0"):
        DeepPredictivePolicy(env, search="reps", reps_epsilon=0.0)
    with pytest.raises(ValueError, match="reps_baseline='mean' is not accepted; accepted values: \\('loo', 'dual'\\)"):
        DeepPredictivePolicy(env, search="reps", reps_baseline="mean")
    with pytest.raises(ValueError, match="model_samples must be >= 2, model_epsilon > 0, model_select >= 1 and model_kappa >= 0"):
        DeepPredictivePolicy(env, search="model", model_kappa=-1.0)


def test_policy_search_over_the_latent_improves_the_throws(data_dir):
    """Seeded: 150 trials raise the mean qualitative category of held-out throws by at least 0.4 (measured: 0.9 -> 1.7;
    0.9 -> 1.6 with search="rwr").

    The state observation stands in for the perception here (the upper-bound ablation), and a small
    VAE on 300 expert throws for the behaviour super-layer, so the test fits in CI.
    """
    torch.set_num_threads(1)
    env = gym.make("SMC/ThrowBandit-v0", obs_mode="state", reward_mode="qualitative")
    agent = DeepPredictivePolicy(env, perception="state", n_trajectories=300, vae_epochs=60, vae_hidden=(128, 64), data_dir=data_dir,
                                 seed=0)
    agent.pretrain()
    evaluation = gym.make("SMC/ThrowBandit-v0", obs_mode="state", reward_mode="qualitative")

    def mean_category() -> float:
        rewards = []
        for seed in range(5000, 5040):  # targets the trials never saw
            observation, _ = evaluation.reset(seed=seed)
            rewards.append(evaluation.step(agent.predict(observation, deterministic=True)[0])[1])
        return float(np.mean(rewards))

    before = mean_category()
    agent.learn(150)
    assert mean_category() >= before + 0.4


def test_the_state_ablation_sees_the_named_parts_and_reuses_the_image_data_set(data_dir):
    torch.set_num_threads(1)
    make_agent(data_dir).load_dataset()  # the image agent's data set: the trajectories with labeled images
    before = sorted(os.listdir(data_dir))
    env = gym.make("SMC/ThrowBandit-v0", obs_mode="state", reward_mode="qualitative")
    agent = DeepPredictivePolicy(env, data_dir=data_dir, seed=0, perception="state", state_parts=("target",), **TINY).pretrain()
    assert sorted(os.listdir(data_dir)) == before  # no state-only data set was written
    observation, _ = env.reset(seed=5)
    features = agent.features(observation[None])
    target = env.unwrapped.task.observation_slices["target"]
    assert features.shape == (1, 2)
    np.testing.assert_allclose(features[0].numpy() * agent.state_std.numpy() + agent.state_mean.numpy(), observation[target], rtol=1e-5)
    with pytest.raises(ValueError, match="state_parts"):
        DeepPredictivePolicy(env, perception="state", state_parts=("bins",), **TINY)


def test_a_file_saved_before_the_search_option_loads_as_the_clipped_search(data_dir, tmp_path):
    torch.set_num_threads(1)
    agent = make_agent(data_dir, search="ppo")
    agent.learn(10)
    agent.save(str(tmp_path / "old"))
    archive = torch.load(str(tmp_path / "old.pt"), weights_only=True)
    meta = json.loads(archive["meta"])
    for key in ("search", "policy_degree", "rwr_beta", "rwr_ridge", "reps_epsilon", "reps_baseline", "std_end", "std_decay_trials", "state_parts"):
        del meta["hyperparameters"][key]  # what a file of the first version holds
    archive["meta"] = json.dumps(meta)
    torch.save(archive, str(tmp_path / "old.pt"))
    loaded = DeepPredictivePolicy.load(str(tmp_path / "old"), env=gym.make("SMC/ThrowBandit-v0", reward_mode="qualitative"))
    observation, _ = gym.make("SMC/ThrowBandit-v0").reset(seed=2)
    assert loaded.search == "ppo" and loaded.reps_baseline == "dual"  # REPS files from before the option used the dual's baseline
    np.testing.assert_array_equal(loaded.predict(observation, deterministic=True)[0], agent.predict(observation, deterministic=True)[0])
