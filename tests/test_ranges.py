"""Maze-v0's rangefinders: readings of the pose the step reports, and the seeded beam-model noise."""

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim  # noqa: F401
from sim.range_noise import BeamNoise


def ranges_at(env, qpos) -> np.ndarray:
    """The rangefinders cast afresh, with sensors on, at ``qpos``: the reference."""
    m = env.model
    d = mujoco.MjData(m)
    saved = m.opt.disableflags
    m.opt.disableflags = 0
    d.qpos[:] = qpos
    mujoco.mj_forward(m, d)
    m.opt.disableflags = saved
    return d.sensordata.copy()


def test_readings_belong_to_the_reported_pose():
    env = gym.make("testbed/Maze-v0", layout="labyrinth", slip=0.2).unwrapped
    obs, info = env.reset(seed=0)
    assert np.array_equal(obs[5:], ranges_at(env, env.data.qpos))
    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(60):
        obs, _, term, trunc, info = env.step(int(rng.integers(1, 5)))
        ref = ranges_at(env, env.data.qpos)
        worst = max(worst, float(np.max(np.abs(obs[5:] - ref))))
        assert np.array_equal(obs[5:], info["ranges"])
        assert obs[0] == env.data.qpos[0] and obs[1] == env.data.qpos[1]
    assert worst < 1e-9
    # and the bodies' poses are those of the reported state too (what RecordRun logs)
    d = mujoco.MjData(env.model)
    d.qpos[:] = env.data.qpos
    mujoco.mj_kinematics(env.model, d)
    assert np.allclose(d.xpos, env.data.xpos, atol=1e-12)


def test_noise_is_off_by_default_and_seeded_when_on():
    env = gym.make("testbed/Maze-v0", layout="grid3x3").unwrapped
    obs, info = env.reset(seed=0)
    assert np.array_equal(obs[5:], info["ranges"])
    kw = dict(layout="grid3x3", range_sigma_hit=0.05, range_p_short=0.1, range_p_max=0.05, range_p_rand=0.05)
    runs = []
    for _ in range(2):
        noisy = gym.make("testbed/Maze-v0", **kw)
        o, i = noisy.reset(seed=3)
        seq = [o[5:].copy()]
        for a in (2, 2, 3, 3, 4):
            o, _, _, _, i = noisy.step(a)
            seq.append(o[5:].copy())
        runs.append(np.array(seq))
        assert not np.array_equal(o[5:], i["ranges"])
    assert np.array_equal(runs[0], runs[1])
    check_env(gym.make("testbed/Maze-v0", **kw).unwrapped)


def test_each_error_mode_has_its_distribution():
    rng = np.random.default_rng(0)
    z = np.full(200_000, 3.0)
    hit = BeamNoise(sigma_hit=0.1, z_max=10.0).sample(z, rng)
    assert abs(hit.mean() - 3.0) < 0.002 and abs(hit.std() - 0.1) < 0.002
    assert np.all(BeamNoise(p_max=1.0, z_max=10.0).sample(z, rng) == 10.0)
    rand = BeamNoise(p_rand=1.0, z_max=10.0).sample(z, rng)
    assert abs(rand.mean() - 5.0) < 0.05 and rand.min() >= 0 and rand.max() < 10
    lam = 0.7
    short = BeamNoise(p_short=1.0, lambda_short=lam, z_max=10.0).sample(z, rng)
    mean = 1 / lam - 3.0 * math.exp(-lam * 3.0) / (1 - math.exp(-lam * 3.0))  # truncated-exponential mean
    assert short.max() <= 3.0 and abs(short.mean() - mean) < 0.01
    mix = BeamNoise(sigma_hit=0.1, p_short=0.2, p_max=0.1, p_rand=0.1, z_max=10.0).sample(z, rng)
    assert abs(np.mean(mix == 10.0) - 0.1) < 0.005


def test_the_density_integrates_to_one():
    noise = BeamNoise(sigma_hit=0.2, p_short=0.1, lambda_short=0.5, p_max=0.05, p_rand=0.05, z_max=8.0)
    for zt in (0.7, 3.0, 7.9):
        grid = np.linspace(0.0, 8.0, 400_001)[:-1]
        dens = np.exp(noise.logpdf(grid, zt))
        total = float(np.sum(dens) * (grid[1] - grid[0])) + float(np.exp(noise.logpdf(8.0, zt)))
        assert total == pytest.approx(1.0, abs=2e-3), zt


@pytest.mark.parametrize("kw,message", [(dict(range_sigma_hit=-0.1), "sigma_hit must be a number in"),
                                        (dict(range_p_short=0.6, range_p_rand=0.6), "must be <= 1"),
                                        (dict(range_lambda_short=0.0), "lambda_short must be a number > 0")])
def test_bad_noise_parameters_are_named(kw, message):
    with pytest.raises(ValueError, match=message):
        gym.make("testbed/Maze-v0", layout="grid3x3", **kw)
