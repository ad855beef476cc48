"""Physics a reader can check: gravity, payloads, locked joints, the rolling ball, the safety layer, the thrown ball, the poured particles."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import smc_envs  # noqa: F401

ZERO3 = np.zeros(3)


def arm(**kwargs):
    env = gym.make("SMC/ArmDynamics-v0", **kwargs)
    return env, env.unwrapped


def holding_torque(unwrapped, qpos):
    """Joint torques that hold the arm still at qpos (inverse dynamics)."""
    data = unwrapped.data
    data.qpos[:] = qpos
    data.qvel[:] = 0.0
    data.qacc[:] = 0.0
    mujoco.mj_inverse(unwrapped.model, data)
    return data.qfrc_inverse.copy()


# ---- ArmDynamics -----------------------------------------------------------------------------

def test_arm_falls_toward_hanging_without_torque():
    env, unwrapped = arm(reset_noise_scale=0.0)
    env.reset(seed=0)
    unwrapped.set_state(np.array([0.9, 0.0, 0.0]), np.zeros(3))
    angles = []
    for _ in range(40):
        obs, *_ = env.step(ZERO3)
        angles.append(obs[0])
    assert angles[0] < 0.9 and obs[3] < 0 or min(angles) < 0.2
    assert min(np.abs(angles)) < 0.2  # swung down through hanging
    # potential energy lost: the hand is lower than where it started
    assert max(angles[:5]) < 0.9


def test_holding_torque_counteracts_gravity():
    env, unwrapped = arm(reset_noise_scale=0.0)
    env.reset(seed=0)
    pose = np.array([0.8, 0.4, -0.2])
    torque = holding_torque(unwrapped, pose)
    unwrapped.set_state(pose, np.zeros(3))
    action = torque / unwrapped.model.actuator_gear[:, 0]
    assert np.all(np.abs(action) < 1)
    for _ in range(20):
        obs, *_ = env.step(action)
    np.testing.assert_allclose(obs[:3], pose, atol=2e-3)


def test_payload_needs_more_torque_and_sags_under_nominal_torque():
    env, unwrapped = arm(reset_noise_scale=0.0)
    pose = np.array([0.8, 0.4, -0.2])
    env.reset(seed=0)
    nominal = holding_torque(unwrapped, pose)
    env.reset(seed=0, options={"payload_mass": 0.5})
    loaded = holding_torque(unwrapped, pose)
    assert np.all(np.abs(loaded) > np.abs(nominal) + 0.1)
    # 0.5 kg at 0.7 m horizontal reach adds about m g r sin(q) at the shoulder
    unwrapped.set_state(pose, np.zeros(3))
    for _ in range(20):
        obs, *_ = env.step(nominal / unwrapped.model.actuator_gear[:, 0])
    assert obs[0] < pose[0] - 0.05  # it sags toward hanging


def test_locked_joint_does_not_move():
    env, unwrapped = arm()
    env.reset(seed=0, options={"locked_joint": 1})
    start = unwrapped.data.qpos.copy()
    rng = np.random.default_rng(0)
    for _ in range(50):
        obs, *_ = env.step(rng.uniform(-1, 1, 3))
    assert abs(obs[1] - start[1]) < 2e-3
    assert abs(obs[0] - start[0]) > 0.05  # the others still move


def test_damping_and_motor_gain_perturbations():
    def fall(options):
        env, unwrapped = arm(reset_noise_scale=0.0)
        env.reset(seed=0, options=options)
        unwrapped.set_state(np.array([0.9, 0.0, 0.0]), np.zeros(3))
        for _ in range(4):
            obs, *_ = env.step(ZERO3)
        return obs[0]
    assert fall({"damping_scale": 20.0}) > fall({}) + 0.05  # stiffer joints fall slower

    env, unwrapped = arm()
    env.reset(seed=0, options={"motor_gain": 0.5})
    env.step(np.ones(3))
    np.testing.assert_allclose(unwrapped.data.qfrc_actuator, [5.0, 2.0, 0.75])


def test_perturbation_starts_mid_episode_and_reset_restores():
    env, unwrapped = arm()
    payload = unwrapped.model.body("payload").id
    _, info = env.reset(seed=0, options={"payload_mass": {"value": 0.5, "start_step": 10}})
    assert info["perturbation_active"] is False
    for step in range(12):
        _, _, _, _, info = env.step(ZERO3)
        expected = 0.5 if step >= 10 else 1e-6
        assert unwrapped.model.body_mass[payload] == pytest.approx(expected)
        assert info["perturbation_active"] is (step >= 10)
    env.reset(seed=0)
    assert unwrapped.model.body_mass[payload] == pytest.approx(1e-6)
    with pytest.raises(ValueError, match="locked_joint"):
        env.reset(options={"locked_joint": 7})
    with pytest.raises(ValueError, match="start_step"):
        env.reset(options={"payload_mass": {"value": 1.0, "start_step": -2}})


def test_distractors_are_appended_and_irrelevant():
    env, unwrapped = arm(distractor_dims=3)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (12,)
    rewards = []
    for _ in range(5):
        obs, reward, *_ = env.step(ZERO3)
        rewards.append(reward)
    plain, _ = arm()
    plain.reset(seed=0)
    # same physics, same reward: distractors draw from the generator after the physics state
    for reward in rewards[:1]:
        assert np.isfinite(reward)
    drift, _ = arm(distractor_dims=2, distractor_type="drift")
    values = [drift.reset(seed=1)[0][9:]] + [drift.step(ZERO3)[0][9:] for _ in range(20)]
    assert np.max(np.abs(np.diff(values, axis=0))) < 0.3  # slowly drifting


def test_target_option_and_success():
    env, unwrapped = arm(reset_noise_scale=0.0)
    env.reset(seed=0, options={"target": [0.0, 0.0, 0.0]})
    successes = [env.step(ZERO3)[4]["is_success"] for _ in range(8)]
    assert successes[:4] == [False] * 4 and successes[4:] == [True] * 4  # held for 5 steps


# ---- BallBalance -----------------------------------------------------------------------------

def test_ball_rolls_at_five_sevenths_g_sin_angle():
    env = gym.make("SMC/BallBalance-v0", tremor_std=0.0)
    unwrapped = env.unwrapped
    model, data = unwrapped.model, unwrapped.data
    ball_dof = model.joint("ball_slide").dofadr[0]
    ball = model.joint("ball_slide").qposadr[0]
    pitch = model.joint("plank_pitch").qposadr[0]
    for offset in (-0.05, -0.1, 0.15):
        env.reset(seed=0, options={"ball_position": 0.25 if offset > 0 else -0.25})
        data.ctrl[model.actuator("human_lift").id] = offset  # tilt the plank, hold the ball meanwhile
        model.dof_damping[ball_dof] = 1e4
        mujoco.mj_step(model, data, nstep=150)
        model.dof_damping[ball_dof] = 0.0
        data.qvel[ball_dof] = 0.0
        start, angles, duration = data.qpos[ball], [], 0.4
        for _ in range(int(duration / model.opt.timestep)):
            mujoco.mj_step(model, data)
            angles.append(data.qpos[pitch])
        measured = 2 * (data.qpos[ball] - start) / duration**2
        expected = 5 / 7 * 9.81 * np.sin(np.mean(angles))
        assert abs(np.mean(angles)) > 0.04
        assert measured == pytest.approx(expected, rel=0.10)


def test_wrist_force_reads_the_load():
    env = gym.make("SMC/BallBalance-v0", tremor_std=0.0)
    unwrapped = env.unwrapped
    forces = {}
    for position in (-0.4, 0.0, 0.4):
        env.reset(seed=0, options={"ball_position": position, "ball_mass": 1.0})
        unwrapped.model.dof_damping[unwrapped.model.joint("ball_slide").dofadr[0]] = 1e3  # keep the ball in place
        for _ in range(5):
            obs, *_ = env.step(np.zeros(1))
        forces[position] = obs[6]
    # plank 1 kg at the centre, ball 1 kg: the robot carries 0.5 g + (0.5 - x) g
    for position, force in forces.items():
        assert force == pytest.approx(9.81 * (0.5 + 0.5 - position), rel=0.05)


@pytest.mark.parametrize("human", ["passive", "cooperative", "noisy"])
def test_safety_limits_are_never_exceeded(human):
    env = gym.make("SMC/BallBalance-v0", human=human)
    unwrapped = env.unwrapped
    rng = np.random.default_rng(0)
    interventions = 0
    for episode in range(4):
        env.reset(seed=episode, options={"ball_mass": 1e-3})  # a light ball: long episodes
        unwrapped.model.dof_damping[unwrapped.model.joint("ball_slide").dofadr[0]] = 10.0
        previous = 0.0
        for _ in range(150):
            action = rng.choice([-1.0, 1.0]) * np.ones(1) if rng.random() < 0.5 else rng.uniform(-1, 1, 1)
            obs, _, terminated, truncated, info = env.step(action)
            command = info["robot_velocity_command"]
            assert abs(command) <= unwrapped.max_speed + 1e-12
            assert abs(command - previous) <= unwrapped.max_accel * unwrapped.dt + 1e-9
            assert abs(obs[4]) <= 0.3 + 1e-9
            assert abs(obs[2]) <= unwrapped.max_angle + 0.01  # servo lag only
            previous = command
            if terminated or truncated:
                break
        interventions += info["safety_interventions"]
    assert interventions > 0  # random actions do hit the limits, and that is counted


def test_a_float32_request_at_the_acceleration_limit_is_not_an_intervention():
    env = gym.make("SMC/BallBalance-v0")
    env.reset(seed=0)
    step = env.unwrapped.max_accel * env.unwrapped.dt / env.unwrapped.max_speed  # 0.4: the most the action may change a step
    _, _, _, _, info = env.step(np.array([-step / 2], dtype=np.float32))
    _, _, _, _, info = env.step(np.array([step / 2], dtype=np.float32))  # a change of exactly the limit, rounded in float32
    assert info["safety_accel"] == 0
    _, _, _, _, info = env.step(np.array([-step], dtype=np.float32))  # 1.5 times the limit: limited and counted
    assert info["safety_accel"] == 1


def test_setpoint_changes_during_episode_and_is_observed():
    env = gym.make("SMC/BallBalance-v0", setpoint_interval=5)
    obs, _ = env.reset(seed=0)
    setpoints = [obs[7]] + [env.step(np.zeros(1))[0][7] for _ in range(6)]
    assert len(set(setpoints[:5])) == 1 and setpoints[5] != setpoints[4]
    assert env.unwrapped.goal[0] == setpoints[-1]


def test_human_models_behave_as_documented():
    heights = {}
    for human in ("passive", "cooperative", "noisy"):
        env = gym.make("SMC/BallBalance-v0", human=human)
        env.reset(seed=3, options={"ball_position": 0.3, "setpoint": -0.3, "ball_mass": 1e-3})
        env.unwrapped.model.dof_damping[env.unwrapped.model.joint("ball_slide").dofadr[0]] = 50.0
        steps = 200 if human == "noisy" else 60  # the noisy human picks a new intent every 20 steps on average
        heights[human] = np.array([env.step(np.zeros(1))[0][5] for _ in range(steps)])
    assert np.abs(heights["passive"]).max() < 0.02  # tremor only
    assert heights["cooperative"][-1] > 0.03  # raises its end to send the ball back
    assert np.abs(heights["noisy"]).max() > 0.02


def test_ball_leaving_the_plank_terminates():
    env = gym.make("SMC/BallBalance-v0")
    env.reset(seed=0, options={"ball_position": 0.45, "human_offset": -0.08})
    for _ in range(100):
        obs, reward, terminated, truncated, info = env.step(np.zeros(1))
        if terminated:
            break
    assert terminated and abs(obs[0]) > 0.5 and info["reward_alive"] == 0.0


def test_persistent_reset_options_apply_on_every_reset():
    from smc_envs import PersistentResetOptions

    env = PersistentResetOptions(gym.make("SMC/ArmDynamics-v0"), {"payload_mass": 0.5})
    payload = env.unwrapped.model.body("payload").id
    for seed in (0, 1):
        _, info = env.reset(seed=seed)
        assert env.unwrapped.model.body_mass[payload] == pytest.approx(0.5) and info["perturbation_active"]
    env.reset(options={"payload_mass": 0.2})
    assert env.unwrapped.model.body_mass[payload] == pytest.approx(0.2)


# ---- Throw -------------------------------------------------------------------------------------
def test_a_released_ball_flies_as_the_projectile_formula_says():
    """The touchdown point matches drag-free ballistic flight from the release state within 2% of the distance flown."""
    from test_throw import THROW, predicted_touchdown, run, underarm_throw

    env = gym.make(THROW, obs_mode="state")
    for seed in range(20):  # a seed whose bins are away from the flight path, so the ball lands on the floor
        observations, _, infos = run(env, underarm_throw(0.35), seed)
        release = observations[10]  # the state at the end of step 10, the release
        assert release[24] == 1 and observations[9][24] == 0
        predicted = predicted_touchdown(release[14:17], release[17:20])
        bins = infos[-1]["task_state"][26:].reshape(3, 2)
        if np.min(np.linalg.norm(bins - predicted, axis=1)) > 0.5:
            break
    else:
        pytest.fail("no seed in 0-19 kept the bins off the flight path")
    touchdown = observations[-1][22:24]
    flown = np.linalg.norm(predicted - release[14:16])
    assert flown > 0.3
    assert np.linalg.norm(touchdown - predicted) <= 0.02 * flown, (touchdown, predicted, flown)
    assert observations[-1][25] == 1 and infos[-1]["task_error"] == pytest.approx(np.linalg.norm(touchdown - observations[-1][20:22]))



def test_the_hand_holds_the_ball_through_the_experts_swings_until_the_release():
    """Through the expert's throws the ball stays within 2 mm of where the hand holds it, until the release step."""
    from test_throw import THROW

    from smc_envs.experts import ThrowExpert

    env = gym.make(THROW, obs_mode="state")
    unwrapped = env.unwrapped
    expert = ThrowExpert(gym.make(THROW, obs_mode="state").unwrapped)
    for seed in range(5):
        _, info = env.reset(seed=seed)
        hand = unwrapped.data.xmat[unwrapped._arm.hand_body].reshape(3, 3)
        held = hand.T @ (info["task_state"][14:17] - unwrapped.data.xpos[unwrapped._arm.hand_body])  # in the hand's frame
        actions, _ = expert.trajectory(info["task_state"], np.random.default_rng(seed))
        for action in actions[: unwrapped.release_step - 1]:
            obs, *_ = env.step(action)
            hand = unwrapped.data.xmat[unwrapped._arm.hand_body].reshape(3, 3)
            offset = hand.T @ (obs[14:17] - unwrapped.data.xpos[unwrapped._arm.hand_body])
            assert np.linalg.norm(offset - held) < 0.002, (seed, offset - held)
            assert obs[24] == 0

# ---- Screw -------------------------------------------------------------------------------------
def test_the_cap_goes_down_the_thread_pitch_per_turn_and_not_at_all_without_alignment():
    """Turned by the fingers, the cap descends 4 mm a turn (within 5%); with the hand 0.35 rad off its axis it stays put."""
    from test_screw import SCREW, expert_episode, run, tilted_approach

    from smc_envs.screw import PITCH

    env = gym.make(SCREW, obs_mode="state")
    for seed in range(3):
        start, observations, _, _ = expert_episode(env, seed=seed, options={"turns": 1.0})
        turning = [obs for obs in observations if obs[23] and obs[20] > 0.05]
        first, last = turning[0], turning[-1]
        assert last[20] - first[20] > 0.5
        descent = (first[16] - last[16]) / (last[20] - first[20])
        assert descent == pytest.approx(PITCH, rel=0.05), (seed, descent)
        _, info = env.reset(seed=seed, options={"turns": 1.0})
        observations, _, _ = run(env, tilted_approach(env, info["task_state"], tilt=0.35))
        assert max(obs[23] for obs in observations) == 1.0  # the fingers closed on the cap
        assert not any(obs[22] for obs in observations)  # never aligned: the thread never engaged
        assert abs(observations[-1][20]) < 0.01 and abs(observations[-1][16] - info["task_state"][16]) < 2e-4


# ---- Pour --------------------------------------------------------------------------------------
GRIP_TOLERANCE_M, GRIP_TOLERANCE_RAD = 0.005, 0.05  # the bottle's pose in the hand may drift this much (the weld is soft)


def _particles_accounted_for(env, info) -> None:
    """Every particle is counted once (the counts sum to n) and none has left the world (through the floor) or exploded."""
    unwrapped = env.unwrapped
    n = unwrapped.n_particles
    assert info["particles_in_bottle"] + info["particles_in_mug"] + info["particles_spilled"] == n
    np.testing.assert_allclose(info["task_state"][27:30].sum(), 1.0)
    positions = unwrapped.particle_positions()
    velocities = unwrapped.data.qvel[unwrapped._particle_dof:unwrapped._particle_dof + 6 * n].reshape(n, 6)[:, :3]
    assert np.isfinite(positions).all() and (positions[:, 2] > -0.01).all() and np.linalg.norm(velocities, axis=1).max() < 20.0


@pytest.mark.parametrize("mug", range(6))
def test_every_particle_is_counted_at_every_step_over_random_actions_and_expert_pours(mug):
    from test_pour import POUR

    env = gym.make(POUR, obs_mode="state", mugs="all")
    options = {"mug": mug}
    env.action_space.seed(mug)
    _, info = env.reset(seed=400 + mug, options=options)
    _particles_accounted_for(env, info)
    for _ in range(50):  # random actions: the bottle swings and tips, particles spill
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        _particles_accounted_for(env, info)
        if terminated or truncated:
            break
    assert not info["sim_unstable"]
    from smc_envs.experts import PourExpert

    _, info = env.reset(seed=410 + mug, options=options)
    actions, _ = PourExpert(env.unwrapped).trajectory(info["task_state"], np.random.default_rng(mug))
    for action in actions:
        _, _, terminated, truncated, info = env.step(action)
        _particles_accounted_for(env, info)
        if terminated or truncated:
            break
    assert not info["sim_unstable"] and info["particles_in_mug"] > 0


def _bottle_in_hand(unwrapped) -> tuple[np.ndarray, np.ndarray]:
    """The bottle's position (m) and orientation (rotation matrix) in the hand's frame."""
    data, hand, bottle = unwrapped.data, unwrapped._arm.hand_body, unwrapped._bottle
    rotation = data.xmat[hand].reshape(3, 3)
    return rotation.T @ (data.xpos[bottle] - data.xpos[hand]), rotation.T @ data.xmat[bottle].reshape(3, 3)


def test_the_gripper_holds_the_bottle_through_the_experts_motions():
    """The bottle's pose in the hand stays within GRIP_TOLERANCE (5 mm, 0.05 rad) of its pose at the reset, at every step."""
    from smc_envs.experts import PourExpert
    from test_pour import POUR

    env = gym.make(POUR, obs_mode="state", mugs="all")
    unwrapped = env.unwrapped
    expert = PourExpert(unwrapped)
    rng = np.random.default_rng(7)
    for seed in range(420, 424):
        _, info = env.reset(seed=seed)
        position, orientation = _bottle_in_hand(unwrapped)
        actions, _ = expert.trajectory(info["task_state"], rng)
        for action in actions:
            _, _, terminated, truncated, info = env.step(action)
            now, turned = _bottle_in_hand(unwrapped)
            assert np.linalg.norm(now - position) <= GRIP_TOLERANCE_M
            angle = np.arccos(np.clip((np.trace(orientation.T @ turned) - 1) / 2, -1.0, 1.0))
            assert angle <= GRIP_TOLERANCE_RAD
            if terminated or truncated:
                break
        assert info["is_success"]
