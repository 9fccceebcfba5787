"""The Gymnasium environments: API, spaces, autoreset, determinism, rollouts, bad input."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import aviary

SMALL = {"width": 64, "height": 48}


def make(env_id, n=2, **kw):
    return gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **SMALL, **kw)


@pytest.mark.parametrize("env_id", sorted(aviary.ENV_IDS))
def test_make_vec_gives_a_native_vector_env_with_batched_spaces(env_id):
    envs = make(env_id, 3, mask=True, depth=True)
    assert isinstance(envs.unwrapped, gym.vector.VectorEnv)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert envs.num_envs == 3
    obs, info = envs.reset(seed=4)
    assert envs.observation_space.contains(obs)
    assert obs["rgb"].shape == (3, 48, 64, 3) and obs["rgb"].dtype == np.uint8
    assert obs["mask"].shape == (3, 48, 64) and obs["depth"].dtype == np.float32
    assert obs["state"].shape == (3, 13)
    # Observations are the Rust buffers, not copies.
    assert not obs["rgb"].flags["OWNDATA"] and obs["rgb"].base is not None
    if env_id.startswith("aviary/Arena"):
        assert all(isinstance(t, str) and len(t) > 10 for t in obs["instruction"])
        assert envs.single_action_space.shape == (3,)
    else:
        assert "instruction" not in obs
        assert envs.single_action_space.shape == (4,)
    obs, rewards, terminated, truncated, infos = envs.step(envs.action_space.sample())
    assert envs.observation_space.contains(obs)
    assert rewards.shape == (3,) and terminated.dtype == np.bool_
    envs.close()


@pytest.mark.parametrize("env_id", ["aviary/ArenaCage-v0", "aviary/Orchard-v0"])
def test_single_envs_pass_gymnasiums_env_checker(env_id):
    env = gym.make(env_id, **SMALL)
    check_env(env.unwrapped, skip_render_check=False)
    env.close()


def rollout(env_id, seed, steps, n=3):
    envs = make(env_id, n, seed=seed, mask=True)
    rng = np.random.default_rng(0)
    obs, _ = envs.reset()
    frames, rewards, flags = [obs["rgb"].copy()], [], []
    for _ in range(steps):
        a = rng.uniform(envs.action_space.low, envs.action_space.high).astype(np.float32)
        if env_id.startswith("aviary/Arena"):
            a[:, 2] = 0.0
        obs, r, term, trunc, _ = envs.step(a)
        frames.append(obs["rgb"].copy())
        rewards.append(r)
        flags.append((term, trunc))
    return np.stack(frames), np.stack(rewards), flags


@pytest.mark.parametrize("env_id", ["aviary/ArenaCage-v0", "aviary/Orchard-v0"])
def test_same_seed_same_rollout_bit_for_bit(env_id):
    a_frames, a_rewards, a_flags = rollout(env_id, 7, 12)
    b_frames, b_rewards, b_flags = rollout(env_id, 7, 12)
    assert np.array_equal(a_frames, b_frames)
    assert np.array_equal(a_rewards.view(np.uint64), b_rewards.view(np.uint64))
    assert all(np.array_equal(x[0], y[0]) and np.array_equal(x[1], y[1])
               for x, y in zip(a_flags, b_flags))
    c_frames, _, _ = rollout(env_id, 8, 2)
    assert not np.array_equal(a_frames[0], c_frames[0])


def test_seeds_per_sub_env():
    envs = make("aviary/Orchard-v0", 3)
    one, _ = envs.reset(seed=[11, None, 12])
    again, _ = envs.reset(seed=[11, 30, 12])
    assert np.array_equal(one["rgb"][0], again["rgb"][0])
    assert np.array_equal(one["rgb"][2], again["rgb"][2])
    # seed=s gives sub-environment i the seed s + i.
    shifted, _ = envs.reset(seed=10)
    assert np.array_equal(shifted["rgb"][1], one["rgb"][0])
    with pytest.raises(ValueError, match="seed"):
        envs.reset(seed=[1, 2])


def test_random_policy_rollout_autoresets_on_the_next_step():
    envs = make("aviary/Orchard-v0", 4, seed=1, depth=True)
    envs.reset()
    rng = np.random.default_rng(1)
    ended = []
    pending = None
    for step in range(150):
        a = rng.uniform(envs.action_space.low, envs.action_space.high).astype(np.float32)
        obs, r, term, trunc, infos = envs.step(a)
        if pending is not None:
            # The step after an episode ended is the next episode's reset: reward 0,
            # not done, sim time 0.
            for i in np.flatnonzero(pending):
                assert r[i] == 0.0 and not term[i] and not trunc[i]
                assert obs["state"][i, 12] == 0.0
        done = term | trunc
        if done.any():
            summary = infos["episode_summary"]
            assert np.array_equal(summary["_outcome"], done)
            for i in np.flatnonzero(done):
                assert summary["outcome"][i] in {"success", "crash", "timeout", "left-path", "missed"}
                assert summary["success"][i] == (summary["outcome"][i] == "success")
                assert summary["scenario"][i] in {"head-on", "hidden"}
                assert np.isfinite(summary["episode_return"][i])
                ended.append(summary["outcome"][i])
        pending = done
        assert np.all(np.isfinite(obs["depth"])) and np.all(obs["depth"] >= 0)
    assert len(ended) >= 4, ended


def test_bad_input_names_the_problem():
    envs = make("aviary/ArenaCage-v0", 2)
    envs.reset(seed=0)
    a = np.zeros((2, 3), np.float32)
    a[1, 1] = np.nan
    with pytest.raises(ValueError, match=r"actions\[1\]\[1\]"):
        envs.step(a)
    with pytest.raises(ValueError, match="actions"):
        envs.step(np.zeros((2, 4), np.float32))
    with pytest.raises(ValueError, match="world"):
        aviary.AviaryVectorEnv("moon", 1)
    with pytest.raises(ValueError, match="reward.success"):
        aviary.AviaryVectorEnv("orchard", 1, reward={"success": "big"})
    with pytest.raises(ValueError, match="scenarios"):
        aviary.AviaryVectorEnv("orchard", 1, scenarios=["upside-down"])
    with pytest.raises(ValueError, match="num_envs"):
        aviary.AviaryVectorEnv("orchard", 0)
    # The refused steps moved nothing.
    obs, _ = envs.reset(seed=0)
    assert np.all(obs["state"][:, 12] == 0.0)


def test_render_returns_the_frames():
    envs = make("aviary/ArenaLarge-v0", 2, render_mode="rgb_array")
    obs, _ = envs.reset(seed=3)
    frames = envs.render()
    assert len(frames) == 2 and np.array_equal(frames[1], obs["rgb"][1])
