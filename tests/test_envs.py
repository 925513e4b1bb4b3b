import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import SyncVectorEnv

from sim.layouts import EAST, NORTH, SOUTH, STAY, WEST
from sim.worlds import load_model, model_path

ENVS = [("testbed/Maze-v0", {"layout": "grid3x3"}), ("testbed/Maze-v0", {"layout": "old_town", "slip": 0.2}),
        ("testbed/Cart-v0", {}), ("testbed/Cart-v0", {"target": "waypoints", "sensor": "beacon"}),
        ("testbed/LostTraveller-v0", {})]


@pytest.mark.parametrize("env_id,kwargs", ENVS)
def test_env_checker_passes(env_id, kwargs):
    env = gym.make(env_id, **kwargs)
    check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("env_id,kwargs", ENVS)
def test_same_seed_same_episode_bit_for_bit(env_id, kwargs):
    def run(seed):
        env = gym.make(env_id, **kwargs)
        env.action_space.seed(seed)
        obs, _ = env.reset(seed=seed)
        out = [np.atleast_1d(np.asarray(obs, dtype=float))]
        for _ in range(30):
            obs, r, term, trunc, info = env.step(env.action_space.sample())
            out.append(np.append(np.atleast_1d(np.asarray(obs, dtype=float)), r))
            if term or trunc:
                obs, _ = env.reset()
        return np.concatenate(out)

    a, b, c = run(3), run(3), run(4)
    assert a.tobytes() == b.tobytes()
    assert a.tobytes() != c.tobytes()


def test_mujoco_envs_expose_model_and_data():
    for env_id, kw in ENVS[:3]:
        env = gym.make(env_id, **kw).unwrapped
        assert isinstance(env.model, mujoco.MjModel) and isinstance(env.data, mujoco.MjData)


def test_maze_one_step_east_reaches_the_next_cell_unless_a_wall(maze3):
    env = maze3.unwrapped
    lay = env.layout
    for cell in lay.free_cells:
        if cell in lay.goals:
            continue
        for a in (NORTH, EAST, SOUTH, WEST):
            obs, info = env.reset(seed=0, options={"start": cell})
            obs, reward, term, trunc, info = env.step(a)
            expected = lay.step(cell, a)
            assert info["cell"] == expected, (cell, a)
            # the robot ends near the cell centre, or pressed against the wall it bumped
            x, y = lay.cell_to_world(expected)
            assert abs(obs[0] - x) < 0.25 and abs(obs[1] - y) < 0.25
            if expected == cell:
                assert reward == -5.0
            elif expected in lay.goals:
                assert reward == 100.0 and term
            else:
                assert reward == -1.0 and not term


def test_maze_wall_stops_the_robot_by_contact(maze3):
    env = maze3.unwrapped
    env.reset(seed=0)  # north-west corner, wall to the north
    ncon = 0
    env.data.ctrl[:] = [0.0, 4.0, 0.0]  # push north by hand, watching the contacts
    for _ in range(10):
        mujoco.mj_step(env.model, env.data)
        ncon = max(ncon, env.data.ncon)
    assert ncon > 0
    assert env.data.qpos[1] < 3.0 - 0.25  # the chassis (radius 0.3) stays inside, up to soft-contact depth


def test_maze_walk_to_goal_and_rewards(maze3):
    obs, info = maze3.reset(seed=1)
    total, steps = 0.0, 0
    for a in (STAY, EAST, EAST, SOUTH, SOUTH):
        obs, r, term, trunc, info = maze3.step(a)
        total += r
        steps += 1
    assert info["cell"] == (2, 2) and term
    assert total == -5 - 1 - 1 - 1 + 100


def test_maze_custom_rewards():
    env = gym.make("testbed/Maze-v0", layout="grid3x3", reward_move=-0.5, reward_bump=-2.0, reward_stay=-3.0)
    env.reset(seed=0)
    assert env.step(NORTH)[1] == -2.0
    assert env.step(STAY)[1] == -3.0
    assert env.step(EAST)[1] == -0.5


def test_slip_goes_where_commanded_about_80_percent():
    env = gym.make("testbed/Maze-v0", layout="random:6x6:1", slip=0.2).unwrapped
    env.reset(seed=7)
    n, straight, left, right = 1500, 0, 0, 0
    for k in range(n):
        a = (k % 4) + 1
        _, _, term, _, info = env.step(a)
        straight += info["move"] == a
        left += info["move"] == (a - 2) % 4 + 1
        right += info["move"] == a % 4 + 1
        if term:
            env.reset()
    # binomial standard error at n=1500: sqrt(.8*.2/1500) = 0.010; allow 4 sigma
    assert abs(straight / n - 0.8) < 0.04
    assert abs(left / n - 0.1) < 0.031 and abs(right / n - 0.1) < 0.031
    assert straight + left + right == n


@pytest.mark.parametrize("layout", ["grid3x3", "old_town", "random:5x5:2"])
def test_slip_moves_match_the_physics(layout):
    """Over a long random walk, MuJoCo's contacts realise exactly the grid model's moves."""
    env = gym.make("testbed/Maze-v0", layout=layout, slip=0.5).unwrapped
    env.reset(seed=2)
    lay = env.layout
    cell = lay.start
    rng = np.random.default_rng(3)
    for _ in range(400):
        _, _, term, _, info = env.step(int(rng.integers(5)))
        assert info["cell"] == lay.step(cell, info["move"])
        cell = info["cell"]
        if term:
            env.reset()
            cell = lay.start


def test_time_limit_truncates_not_terminates():
    env = gym.make("testbed/Maze-v0", layout="old_town", max_episode_steps=5)
    env.reset(seed=0)
    for k in range(5):
        _, _, term, trunc, _ = env.step(STAY)
    assert not term and trunc


def test_sync_vector_env():
    for env_id, kw in ENVS:
        venv = SyncVectorEnv([lambda e=env_id, k=kw: gym.make(e, **k) for _ in range(2)])
        obs, _ = venv.reset(seed=[1, 2])
        assert len(obs) == 2
        obs, rew, term, trunc, _ = venv.step(venv.action_space.sample())
        assert rew.shape == (2,)
        venv.close()


@pytest.mark.parametrize("kwargs,word", [({"slip": 1.5}, r"slip must be a probability in \[0, 1\]"),
                                         ({"slip": -0.1}, "slip"), ({"frame_skip": 0}, "frame_skip must be an integer >= 1"),
                                         ({"render_mode": "human"}, "render_mode"),
                                         ({"reward_goal": float("nan")}, "reward_goal")])
def test_maze_bad_arguments(kwargs, word):
    from sim.maze_env import MazeEnv
    with pytest.raises(ValueError, match=word):
        MazeEnv(layout="grid3x3", **kwargs)


@pytest.mark.parametrize("action", [5, -1, 1.5, "east", None])
def test_maze_bad_action(maze3, action):
    maze3.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be an integer in \[0, 4\]"):
        maze3.unwrapped.step(action)


@pytest.mark.parametrize("action", [[np.nan], [11.0], [-10.5], [1.0, 2.0]])
def test_cart_bad_action(action):
    env = gym.make("testbed/Cart-v0").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be one finite force in \[-10.0, 10.0\]"):
        env.step(action)


def test_unstable_physics_truncates_with_flag():
    for env_id, action in (("testbed/Maze-v0", EAST), ("testbed/Cart-v0", [0.0])):
        env = gym.make(env_id).unwrapped
        env.reset(seed=0)
        env.data.qvel[:] = 1e300
        obs, reward, term, trunc, info = env.step(action)
        assert trunc and not term and info.get("unstable") is True
        assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs)


def test_unstable_physics_writes_no_log_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    env = gym.make("testbed/Cart-v0").unwrapped
    env.reset(seed=0)
    env.data.qvel[:] = np.inf
    assert env.step([0.0])[4]["unstable"]
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_missing_and_malformed_mjcf(tmp_path):
    with pytest.raises(ValueError, match="nope.xml: MJCF file not found"):
        load_model(tmp_path / "nope.xml")
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco>\n  <worldbody>\n    <geom type='box' size='1 1'\n  </worldbody>\n</mujoco>\n")
    with pytest.raises(ValueError, match=r"(?is)bad.xml: .*line"):
        load_model(bad)
    wrong = tmp_path / "wrong.xml"
    wrong.write_text("<mujoco><worldbody><geom type='sphere' bogus='1'/></worldbody></mujoco>")
    with pytest.raises(ValueError, match=r"wrong.xml: .*bogus"):
        load_model(wrong)


def test_cart_model_is_plausible():
    m = load_model(model_path("cart.xml"))
    assert m.njnt == 1 and m.jnt_limited[0] and tuple(m.jnt_range[0]) == (-2.0, 2.0)
    assert 0.5 <= m.body("cart").mass[0] <= 20 and m.dof_damping[0] > 0
    assert m.nu == 1 and m.nsensor == 2


def test_cart_tracks_info_and_reward():
    env = gym.make("testbed/Cart-v0", sensor="outliers", disturbance_std=1.0).unwrapped
    obs, info = env.reset(seed=5)
    for _ in range(20):
        obs, r, term, trunc, info = env.step([5.0])
    assert info["truth"][0] == obs[0] and info["truth"][1] == obs[1]
    assert r == pytest.approx(-(obs[0] - obs[2]) ** 2 - 1e-3 * 25.0)
    assert info["measurement"].shape == (1,)
    assert obs[1] > 0  # pushed right


def test_cart_pressed_into_an_end_stop_stays_in_its_observation_space():
    env = gym.make("testbed/Cart-v0", disturbance_std=5.0).unwrapped
    env.reset(seed=0)
    beyond = 0
    for _ in range(300):
        obs, _, _, _, info = env.step(np.array([10.0], dtype=np.float32))
        assert env.observation_space.contains(obs)
        beyond += info["truth"][0] > 2.0
    assert beyond > 0  # the soft end stop does let the true cart sink past 2 m: the clamp is needed
    assert obs[0] == 2.0


def test_cart_waypoints_are_seeded():
    a = gym.make("testbed/Cart-v0", target="waypoints")
    b = gym.make("testbed/Cart-v0", target="waypoints")
    xa = [a.reset(seed=1)[0]] + [a.step([0.0])[0] for _ in range(200)]
    xb = [b.reset(seed=1)[0]] + [b.step([0.0])[0] for _ in range(200)]
    assert np.array_equal(xa, xb)
    assert np.ptp(np.array(xa)[:, 2]) > 0.1


def test_lost_traveller_rewards_and_mask():
    env = gym.make("testbed/LostTraveller-v0")
    s, info = env.reset(seed=0, options={"start": "A"})
    assert s == 0 and info["action_mask"].tolist() == [1, 1, 0, 0, 0, 0]
    assert env.step(0)[:3] == (0, -5.0, False)  # stay
    assert env.step(3)[:3] == (0, -5.0, False)  # A-D: no door
    assert env.step(1)[:3] == (1, 0.0, False)   # A-B
    assert env.step(2)[:3] == (2, 0.0, False)   # B-C
    s, r, term, trunc, info = env.step(5)       # C-F
    assert (s, r, term, trunc) == (5, 100.0, True, False)
    starts = {env.reset(seed=k)[0] for k in range(60)}
    assert starts == {0, 1, 2, 3, 4}


def test_lost_traveller_bad_start():
    env = gym.make("testbed/LostTraveller-v0")
    with pytest.raises(ValueError, match="options\\['start'\\]"):
        env.reset(options={"start": "Q"})


def test_render_rgb_array(needs_gl):
    for env_id in ("testbed/Maze-v0", "testbed/Cart-v0"):
        env = gym.make(env_id, render_mode="rgb_array", width=64, height=48)
        env.reset(seed=0)
        frame = env.render()
        assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8 and frame.std() > 1
        env.close()


def test_async_vector_env():
    from gymnasium.vector import AsyncVectorEnv
    venv = AsyncVectorEnv([lambda: gym.make("testbed/Maze-v0", layout="grid3x3", slip=0.2) for _ in range(2)])
    try:
        obs, info = venv.reset(seed=[3, 4])
        assert obs.shape == (2, 13)
        for _ in range(5):
            obs, rew, term, trunc, info = venv.step(np.array([2, 3]))
        assert rew.shape == (2,) and "cell" in info
    finally:
        venv.close()
