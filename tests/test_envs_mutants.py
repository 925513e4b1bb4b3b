"""The environments' contracts worked by hand: spaces, reset and step, rewards, info keys, seeding and
the exact refusals (the mutation triage of sim/traveller_env.py, sim/worlds.py, sim/cart_env.py and
sim/maze_env.py)."""

import re

import numpy as np
import pytest

from sim.traveller_env import LostTravellerEnv, reward_matrix

N = np.nan
# old_town's doors A-B, B-C, B-D, C-D, C-F, D-E, E-F; the diagonal is staying (-5), a door 0, into F +100
STORY = np.array([[-5, 0, N, N, N, N],
                  [0, -5, 0, 0, N, N],
                  [N, 0, -5, 0, N, 100],
                  [N, 0, 0, -5, 0, N],
                  [N, N, N, 0, -5, 100],
                  [N, N, 0, N, 0, -5]])


# -- sim/traveller_env.py --------------------------------------------------------------------------

def test_reward_matrix_defaults_and_every_entry_of_custom_rewards():
    assert np.array_equal(reward_matrix(), STORY, equal_nan=True)
    # distinct values, so a door read the wrong way round (into F from F's side) shows
    R = reward_matrix("old_town", reward_stay=-2.0, reward_door=0.5, reward_goal=7.0)
    want = np.where(STORY == -5, -2.0, np.where(STORY == 100, 7.0, np.where(STORY == 0, 0.5, N)))
    assert np.array_equal(R, want, equal_nan=True)
    assert R[2, 5] == 7.0 and R[5, 2] == 0.5 and R[4, 5] == 7.0 and R[5, 4] == 0.5


def test_traveller_spaces_mask_and_defaults():
    env = LostTravellerEnv()
    assert env.observation_space.n == 6 and env.action_space.n == 6
    assert np.array_equal(env.R, STORY, equal_nan=True)
    assert env.mask.dtype == np.int8 and env.mask.tolist() == (~np.isnan(STORY)).astype(int).tolist()
    # unwrapped and not yet reset, the traveller stands in A: a door move to B costs the door's 0
    assert env.step(1)[:3] == (1, 0.0, False)


def test_traveller_custom_rewards_reach_every_kind_of_move():
    env = LostTravellerEnv(reward_stay=-2, reward_door=0.5, reward_goal=7.0)
    s, info = env.reset(seed=0, options={"start": "C"})
    assert (s, info["square"], info["action_mask"].tolist()) == (2, "C", [0, 1, 1, 1, 0, 1])
    s, r, term, trunc, info = env.step(0)  # stay: reward_stay as a Python float (given the int -2)
    assert (s, r, term, trunc) == (2, -2.0, False, False) and type(r) is float
    s, r, term, trunc, info = env.step(4)  # C-E: no door, so stays and pays reward_stay
    assert (s, r, term, trunc, info["square"]) == (2, -2.0, False, False, "C") and type(r) is float
    s, r, term, trunc, info = env.step(3)  # C-D through a door
    assert (s, r, term, trunc, info["square"]) == (3, 0.5, False, False, "D") and type(r) is float
    assert info["action_mask"].tolist() == [0, 1, 1, 1, 1, 0] and info["action_mask"].dtype == np.int8
    env.step(4)  # D-E
    s, r, term, trunc, info = env.step(5)  # E-F: the goal terminates, never truncates
    assert (s, r, term, trunc, info["square"]) == (5, 7.0, True, False, "F")
    assert info["action_mask"].tolist() == [0, 0, 1, 0, 1, 1]


def test_traveller_model_p_by_hand():
    env = LostTravellerEnv(reward_stay=-3.0)
    assert env.P(0, 3) == (0, -3.0, False)   # A-D: no door, stays
    assert env.P(4, 5) == (5, 100.0, True)   # E-F
    assert env.P(5, 5) == (5, -3.0, True)    # F stays F: still the goal


def test_traveller_info_mask_is_a_copy():
    env = LostTravellerEnv()
    _, info = env.reset(seed=0, options={"start": 0})
    info["action_mask"][:] = 0
    _, info = env.reset(seed=0, options={"start": 0})
    assert info["action_mask"].tolist() == [1, 1, 0, 0, 0, 0]
    _, _, _, _, info = env.step(0)
    info["action_mask"][:] = 0
    assert env.mask[0].tolist() == [1, 1, 0, 0, 0, 0]


def test_traveller_random_start_follows_the_seed():
    env = LostTravellerEnv()
    # gymnasium's np_random for seed k is default_rng(k); the start is integers(5): any square but F
    for k in range(8):
        s, info = env.reset(seed=k)
        assert s == int(np.random.default_rng(k).integers(5)) and info["square"] == "ABCDEF"[s]
    assert env.reset(seed=0, options={"start": None})[0] == int(np.random.default_rng(0).integers(5))


def test_traveller_start_by_letter_or_index_and_the_refusals():
    env = LostTravellerEnv()
    assert env.reset(options={"start": "F"})[0] == 5
    assert env.reset(options={"start": np.int64(5)})[0] == 5
    assert env.reset(options={"start": 0})[0] == 0
    # "" and "AB" are substrings of "ABCDEF" but name no square; True is an int but no square
    for bad in ("Q", "", "AB", "a", 6, -1, 2.0, True):
        with pytest.raises(ValueError, match=re.escape(f"options['start'] must be a square 'A'-'F' or 0-5, got {bad!r}")):
            env.reset(options={"start": bad})


def test_traveller_bad_action_message():
    env = LostTravellerEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=re.escape("action must be an integer in [0, 5] (Discrete(6)), got 6 (int)")):
        env.step(6)


# -- sim/worlds.py ---------------------------------------------------------------------------------

# 2 rows x 4 columns at 2 m cells, so that every "* s" and "/ 2" of build_maze shows, and rows != cols
LAB = "name: lab:two\nS..#\n.#.G\n"


def _lab():
    import mujoco

    from sim.layouts import load_layout
    from sim.worlds import build_maze
    m = build_maze(load_layout(LAB, cell_size=2.0), n_rangefinders=4, timestep=0.01).compile()
    return m, mujoco.MjData(m)


def test_wall_runs_by_hand():
    from sim.layouts import load_layout
    from sim.worlds import _wall_runs
    # padded with the outer wall: ######, #S..##, #.#.G#, ######
    assert _wall_runs(load_layout(LAB)) == [(-1, -1, 4), (0, -1, -1), (0, 3, 4), (1, -1, -1), (1, 1, 1), (1, 4, 4),
                                            (2, -1, 4)]


def test_build_maze_geometry_by_hand():
    import mujoco
    m, d = _lab()
    assert m.names.split(b"\x00")[0] == b"maze_lab_two"  # ':' is no MuJoCo name character
    assert m.opt.timestep == 0.01 and m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.opt.gravity.tolist() == [0.0, 0.0, -9.81]
    names = [m.geom(i).name for i in range(m.ngeom)]
    assert names == ["floor"] + [f"wall{i}" for i in range(7)] + ["chassis", "nose"]
    # width 8, height 4: the floor plane's half-sizes are 8/2 + 2 and 4/2 + 2, centred on (4, 2)
    floor = m.geom("floor")
    assert floor.type[0] == mujoco.mjtGeom.mjGEOM_PLANE and floor.size.tolist() == [6.0, 4.0, 0.05]
    assert floor.pos.tolist() == [4.0, 2.0, 0.0] and (floor.contype[0], floor.conaffinity[0]) == (0, 0)
    # wall (r, c0, c1), n = c1 - c0 + 1: half-size (n s / 2, s / 2, 0.25) at ((c0 + n/2) s, (rows - r - 1/2) s, 0.25)
    sizes = [[6, 1], [1, 1], [2, 1], [1, 1], [1, 1], [1, 1], [6, 1]]
    centres = [[4, 5], [-1, 3], [8, 3], [-1, 1], [3, 1], [9, 1], [4, -1]]
    for i in range(7):
        g = m.geom(f"wall{i}")
        assert g.type[0] == mujoco.mjtGeom.mjGEOM_BOX and (g.contype[0], g.conaffinity[0]) == (1, 1)
        assert g.size.tolist() == sizes[i] + [0.25] and g.pos.tolist() == centres[i] + [0.25], i
    goal = m.site("goal_1_3")  # cell (1, 3)'s centre is (3.5 s, 0.5 s)
    assert goal.type[0] == mujoco.mjtGeom.mjGEOM_BOX
    assert goal.size.tolist() == [0.9, 0.9, 0.005] and goal.pos.tolist() == [7.0, 1.0, 0.005]
    assert m.light("sun").pos.tolist() == [4.0, 2.0, 10.0] and m.light("sun").dir.tolist() == [0.0, 0.0, -1.0]
    # the top camera looks straight down from 0.9 * max(8, 4) + 1 = 8.2 m
    top = m.camera("top")
    assert top.pos.tolist() == [4.0, 2.0, 8.2] and top.quat.tolist() == [1.0, 0.0, 0.0, 0.0] and top.fovy[0] == 60.0


def test_build_maze_palette():
    # the colours the top camera's frames and the videos are drawn in
    m, _ = _lab()
    assert m.geom("floor").rgba.tolist() == pytest.approx([0.85, 0.85, 0.8, 1.0])
    for i in range(7):
        assert m.geom(f"wall{i}").rgba.tolist() == pytest.approx([0.35, 0.35, 0.45, 1.0])
    assert m.site("goal_1_3").rgba.tolist() == pytest.approx([0.2, 0.8, 0.3, 0.6])
    assert m.light("sun").diffuse.tolist() == pytest.approx([0.8, 0.8, 0.8])
    assert m.geom("chassis").rgba.tolist() == pytest.approx([0.9, 0.4, 0.1, 1.0])
    assert m.geom("nose").rgba.tolist() == pytest.approx([0.1, 0.1, 0.1, 1.0])


def test_build_maze_robot_by_hand():
    import mujoco
    m, d = _lab()
    # the start (0, 0) is at (0.5 s, 1.5 s) = (1, 3); ref = the start, so qpos is the world position
    assert m.body("robot").pos.tolist() == [1.0, 3.0, 0.15]
    assert [m.joint(i).name for i in range(m.njnt)] == ["x", "y", "yaw"]
    assert m.jnt_type.tolist() == [mujoco.mjtJoint.mjJNT_SLIDE, mujoco.mjtJoint.mjJNT_SLIDE, mujoco.mjtJoint.mjJNT_HINGE]
    assert m.jnt_axis.tolist() == [[1, 0, 0], [0, 1, 0], [0, 0, 1]] and m.qpos0.tolist() == [1.0, 3.0, 0.0]
    ch, nose = m.geom("chassis"), m.geom("nose")
    assert ch.type[0] == mujoco.mjtGeom.mjGEOM_CYLINDER and ch.size.tolist() == pytest.approx([0.6, 0.1, 0.0])
    assert ch.friction.tolist() == pytest.approx([0.1, 0.005, 0.0001])
    assert m.body("robot").mass[0] == pytest.approx(1.001)  # chassis 1 kg + nose 1 g
    # the nose: a 0.1 m box at 0.8 r s = 0.48 m ahead, on top (0.1 + 0.02), touching nothing
    assert nose.type[0] == mujoco.mjtGeom.mjGEOM_BOX and nose.size.tolist() == pytest.approx([0.1, 0.1, 0.02])
    assert nose.pos.tolist() == pytest.approx([0.48, 0.0, 0.12]) and (nose.contype[0], nose.conaffinity[0]) == (0, 0)
    # velocity actuators: gain kv, bias -kv on the velocity; x and y at 40 with |u| <= 20, yaw at 2 with |u| <= 40
    assert [m.actuator(i).name for i in range(m.nu)] == ["vx", "vy", "vyaw"]
    assert m.actuator_trnid[:, 0].tolist() == [0, 1, 2] and m.actuator_ctrllimited.tolist() == [1, 1, 1]
    assert m.actuator_gainprm[:, 0].tolist() == [40.0, 40.0, 2.0]
    assert m.actuator_biasprm[:, 2].tolist() == [-40.0, -40.0, -2.0]
    assert m.actuator_ctrlrange.tolist() == [[-20.0, 20.0], [-20.0, 20.0], [-40.0, 40.0]]


def test_build_maze_rangefinders_by_hand():
    import mujoco
    m, d = _lab()
    assert [m.sensor(k).name for k in range(m.nsensor)] == ["range0", "range1", "range2", "range3"]
    assert m.sensor_type.tolist() == [mujoco.mjtSensor.mjSENS_RANGEFINDER] * 4
    assert m.sensor_objtype.tolist() == [mujoco.mjtObj.mjOBJ_SITE] * 4
    assert m.sensor_objid.tolist() == [m.site(f"rf{k}").id for k in range(4)]
    for k in range(4):
        site = m.site(f"rf{k}")
        assert site.bodyid[0] == m.body("robot").id and site.pos.tolist() == [0.0, 0.0, 0.0]
        # the ray (the site's +z) points along yaw 2 pi k / 4
        ray = np.zeros(3)
        mujoco.mju_rotVecQuat(ray, np.array([0.0, 0.0, 1.0]), site.quat)
        assert ray == pytest.approx([np.cos(np.pi * k / 2), np.sin(np.pi * k / 2), 0.0], abs=1e-12)
    mujoco.mj_forward(m, d)
    # from (1, 3): east to wall2's face at x = 6, north to the outer wall at y = 4, west to x = 0, south to y = 0
    assert d.sensordata.tolist() == pytest.approx([5.0, 1.0, 1.0, 3.0])


def test_yaw_quat_by_hand():
    from sim.worlds import _yaw_quat
    assert _yaw_quat(1.0).tolist() == pytest.approx([np.cos(0.5), 0.0, 0.0, np.sin(0.5)])
    # pitched down: the yaw about z times 90 degrees about y, q (x) (c, 0, s, 0) with c = s = cos(pi/4)
    c, h = np.cos(np.pi / 4), 0.5
    want = [np.cos(h) * c, -np.sin(h) * c, np.cos(h) * c, np.sin(h) * c]
    assert _yaw_quat(1.0, pitch_down=True).tolist() == pytest.approx(want)


def test_build_maze_refuses_no_rangefinders_and_takes_one():
    from sim.layouts import load_layout
    from sim.worlds import build_maze
    with pytest.raises(ValueError, match=re.escape("n_rangefinders must be >= 1, got 0")):
        build_maze(load_layout("grid3x3"), n_rangefinders=0)
    assert build_maze(load_layout("grid3x3"), n_rangefinders=1).compile().nsensor == 1
    m = build_maze(load_layout("grid3x3")).compile()
    assert m.nsensor == 8 and m.opt.timestep == 0.02  # by default 8 rays and TIMESTEP


def test_went_unstable_reads_each_counter():
    import mujoco

    from sim.worlds import went_unstable
    m, d = _lab()
    assert went_unstable(d) is False
    for w in (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQACC):
        mujoco.mj_resetData(m, d)
        d.warning[int(w)].number = 1
        assert went_unstable(d) is True
    # two at once (a bad velocity usually brings a bad acceleration): any count at all is an instability
    for a, b in ((mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL),
                 (mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQACC)):
        mujoco.mj_resetData(m, d)
        d.warning[int(a)].number, d.warning[int(b)].number = 1, 1
        assert went_unstable(d) is True
    mujoco.mj_resetData(m, d)
    d.warning[int(mujoco.mjtWarning.mjWARN_CONTACTFULL)].number = 3  # not an instability
    assert went_unstable(d) is False


def test_model_path_and_load_model_messages(tmp_path):
    from sim.layouts import models_dir
    from sim.worlds import load_model, model_path
    assert model_path("cart.xml") == models_dir() / "cart.xml" and model_path("cart.xml").is_file()
    with pytest.raises(ValueError, match=re.escape(f"'nope.xml' is not a file shipped in models/ ({models_dir() / 'nope.xml'})")):
        model_path("nope.xml")
    with pytest.raises(ValueError, match=re.escape(f"{tmp_path / 'nope.xml'}: MJCF file not found")):
        load_model(str(tmp_path / "nope.xml"))  # a str path is taken too
    assert load_model(str(model_path("cart.xml"))).nu == 1


# -- sim/cart_env.py -------------------------------------------------------------------------------

def _cart(**kw):
    from sim.cart_env import CartEnv
    return CartEnv(**kw)


def test_cart_defaults_and_spaces():
    from sim.sensors import GaussianPosition
    env = _cart()
    assert (env.target, env.amplitude, env.period, env.frame_skip) == ("sine", 1.0, 4.0, 5)
    assert (env.control_cost, env.disturbance_std, env.render_mode) == (1e-3, 0.0, None)
    assert env.dt == pytest.approx(0.05)  # cart.xml's 0.01 s timestep times 5
    assert type(env.sensor) is GaussianPosition and env.sensor.sigma == 0.05  # cart.xml's noise
    a = env.action_space
    assert a.shape == (1,) and a.dtype == np.float32 and a.low.tolist() == [-10.0] and a.high.tolist() == [10.0]
    o = env.observation_space
    assert o.dtype == np.float64 and o.low.tolist() == [-2, -10, -2, -10] and o.high.tolist() == [2, 10, 2, 10]
    assert env.render() is None
    r = _cart(render_mode="rgb_array")._renderer  # made lazily: no GL context needed to read it
    assert (r.width, r.height, r.camera) == (320, 240, "side")
    r = _cart(render_mode="rgb_array", width=64, height=48)._renderer
    assert (r.width, r.height) == (64, 48)


def test_cart_refusals_with_their_messages():
    for kw, msg in (({"target": "step"}, "target must be 'sine' or 'waypoints', got 'step'"),
                    ({"frame_skip": 0}, "frame_skip must be an integer >= 1, got 0"),
                    ({"frame_skip": 2.0}, "frame_skip must be an integer >= 1, got 2.0"),
                    ({"period": 0.0}, "period must be a finite number > 0, got 0.0"),
                    ({"period": float("inf")}, "period must be a finite number > 0, got inf"),
                    ({"control_cost": -0.1}, "control_cost and disturbance_std must be >= 0, got -0.1 and 0.0"),
                    ({"disturbance_std": -1.0}, "control_cost and disturbance_std must be >= 0, got 0.001 and -1.0"),
                    ({"render_mode": "human"}, "render_mode must be None or one of ['rgb_array'], got 'human'"),
                    ({"amplitude": 0.0}, "amplitude must be in (0, 2.0] (the rail), got 0.0"),
                    ({"amplitude": 2.001}, "amplitude must be in (0, 2.0] (the rail), got 2.001")):
        with pytest.raises(ValueError, match="^" + re.escape(msg) + "$"):
            _cart(**kw)
    # the edges that are allowed: one substep, no cost, the whole rail, a waypoint target
    env = _cart(target="waypoints", frame_skip=np.int64(1), control_cost=0.0, amplitude=2.0, period=1e-3)
    assert env.frame_skip == 1 and env.dt == pytest.approx(0.01) and env.amplitude == 2.0


def test_cart_sine_target_by_hand():
    env = _cart(amplitude=0.5, period=2.0)
    # w = 2 pi / 2 = pi: at t = 0.25, x = 0.5 sin(pi/4), v = 0.5 pi cos(pi/4)
    x, v = env.target_at(0.25)
    assert x == pytest.approx(0.5 * np.sin(np.pi / 4)) and v == pytest.approx(0.5 * np.pi * np.cos(np.pi / 4))


def test_cart_waypoint_target_by_hand():
    env = _cart(target="waypoints", amplitude=1.5, period=2.0)
    obs, _ = env.reset(seed=4)
    # the first draw of reset: 64 waypoints uniform in [-A, A] after a start at 0
    want = np.concatenate(([0.0], np.random.default_rng(4).uniform(-1.5, 1.5, 64)))
    assert np.array_equal(env._waypoints, want) and obs[2] == 0.0
    env._waypoints = np.array([0.0, 1.0, -1.0])
    assert env.target_at(1.0) == pytest.approx((0.5, 0.5))    # t/T = 0.5: halfway 0 -> 1 at 1/2 m/s
    assert env.target_at(3.0) == pytest.approx((0.0, -1.0))   # t/T = 1.5: halfway 1 -> -1
    assert env.target_at(5.0) == pytest.approx((0.5, 0.5))    # t/T = 2.5: past the last leg, back to the first


def test_cart_reset_x0_and_info():
    env = _cart(sensor="outliers")
    obs, info = env.reset(seed=0, options={"x0": 0.7})
    assert obs.tolist() == [0.7, 0.0, 0.0, np.pi / 2]  # the sine target at t = 0: x 0, v = A w = 2 pi / 4
    assert info["truth"].tolist() == [0.7, 0.0] and info["time"] == 0.0 and info["measurement"].shape == (1,)
    obs, info = env.reset(seed=0)
    assert obs[0] == 0.0 and info["truth"].tolist() == [0.0, 0.0]  # mj_resetData: x0 does not stick


def _cart_steps(u, f, n):
    # implicitfast with the joint's damping b = 1 on a 2 kg cart, h = 0.01: (m + h b) v' = m v + h (u + f)
    x = v = 0.0
    for _ in range(n):
        v = (2.0 * v + 0.01 * (u + f)) / (2.0 + 0.01)
        x += 0.01 * v
    return x, v


def test_cart_step_physics_and_reward_by_hand():
    env = _cart(control_cost=0.01, frame_skip=3)
    env.reset(seed=0)
    obs, r, term, trunc, info = env.step(np.array([4.0], dtype=np.float32))
    x, v = _cart_steps(4.0, 0.0, 3)
    assert obs[:2] == pytest.approx([x, v], rel=1e-9) and info["time"] == pytest.approx(0.03)
    xt = np.sin(2 * np.pi / 4 * 0.03)
    assert obs[2] == pytest.approx(xt)
    assert r == pytest.approx(-(x - xt) ** 2 - 0.01 * 16.0, rel=1e-9) and type(r) is float
    assert (term, trunc) == (False, False) and "unstable" not in info


def test_cart_disturbance_is_a_seeded_normal_force():
    import copy
    env = _cart(disturbance_std=2.5, frame_skip=2)
    env.reset(seed=3)
    z = copy.deepcopy(env.np_random).standard_normal()  # the step's first draw
    obs, *_ = env.step([1.0])
    assert env.data.qfrc_applied[0] == 2.5 * z
    assert obs[:2] == pytest.approx(_cart_steps(1.0, 2.5 * z, 2), rel=1e-9)


def test_cart_unstable_step():
    env = _cart()
    env.reset(seed=0)
    env.data.qvel[:] = np.inf
    obs, r, term, trunc, info = env.step([0.0])
    assert (r, term, trunc, info["unstable"]) == (0.0, False, True, True) and {"truth", "measurement", "time"} <= set(info)


def test_cart_actions_at_the_edges_and_refused():
    env = _cart()
    env.reset(seed=0)
    for a in (np.array([10.0], dtype=np.float32), np.array([-10.0]), [10.0], (-10.0,), np.array([[3.0]])):
        env.step(a)
        assert env.data.ctrl[0] == float(np.ravel(a)[0])
    for a in (np.array([10.5]), np.array([np.nan]), [np.inf], np.array([1.0, 2.0]), 11.0):
        with pytest.raises(ValueError, match="^" + re.escape(f"action must be one finite force in [-10.0, 10.0] N, got {a!r}") + "$"):
            env.step(a)


def test_cart_observation_clamps_to_its_box():
    env = _cart()
    env.reset(seed=0)
    env.data.qpos[0], env.data.qvel[0] = 2.3, 12.0
    assert env._obs()[:2].tolist() == [2.0, 10.0]
    env.data.qpos[0], env.data.qvel[0] = -2.3, -12.0
    assert env._obs()[:2].tolist() == [-2.0, -10.0]
    assert env._info()["truth"].tolist() == [-2.3, -12.0]  # the truth unclamped
    env.data.qpos[0], env.data.qvel[0] = 1.9, -9.5
    assert env._obs()[:2].tolist() == [1.9, -9.5]


def test_cart_close_drops_the_renderer():
    env = _cart(render_mode="rgb_array")
    env.close()
    assert env._renderer is None and env.render() is None
    env.close()  # twice is fine


# -- sim/maze_env.py -------------------------------------------------------------------------------

def _maze(**kw):
    from sim.maze_env import MazeEnv
    return MazeEnv(**kw)


R2 = np.sqrt(0.5)  # half a cell's diagonal: a 45 degree ray from a cell centre to the corner wall


def test_wrap_and_check_action_edges():
    from sim.maze_env import _wrap, check_action
    assert _wrap(np.pi) == pytest.approx(-np.pi) and _wrap(-np.pi) == pytest.approx(-np.pi)
    assert _wrap(1.5 * np.pi) == pytest.approx(-0.5 * np.pi) and _wrap(0.25) == pytest.approx(0.25)
    assert check_action(0, 5) == 0 and check_action(4, 5) == 4 and type(check_action(np.int8(3), 5)) is int
    assert check_action(np.array(2), 5) == 2 and check_action(np.array(2, dtype=np.uint8), 5) == 2
    for a, text in ((5, "5 (int)"), (-1, "-1 (int)"), (True, "True (bool)"), (np.True_, "np.True_ (bool)"),
                    (2.0, "2.0 (float)"), (np.array(2.0), "array(2.) (ndarray)"), (np.array([2]), "array([2]) (ndarray)")):
        with pytest.raises(ValueError, match="^" + re.escape(f"action must be an integer in [0, 4] (Discrete(5)), got {text}") + "$"):
            check_action(a, 5)


def test_maze_defaults_and_spaces_by_hand():
    env = _maze()
    assert env.layout.name == "old_town" and env.frame_skip == 20 and env.slip == 0.0
    assert env.rewards == {"move": -1.0, "stay": -5.0, "bump": -5.0, "goal": 100.0}
    assert env.dt == pytest.approx(0.4) and env.observation_space.shape == (13,) and env._exact_ranges
    n = env.range_noise
    assert (n.sigma_hit, n.p_short, n.lambda_short, n.p_max, n.p_rand) == (0.0, 0.0, 1.0, 0.0, 0.0)
    assert env.action_space.n == 5 and env.render() is None
    env = _maze(layout="grid3x3", render_mode="rgb_array")  # gymnasium's wrappers read env.render_mode
    assert env.render_mode == "rgb_array" and _maze(layout="grid3x3").render_mode is None
    assert (env._renderer.width, env._renderer.height, env._renderer.camera) == (320, 240, "top")
    # LAB: 4 columns x 2 rows of 2 m cells; range_max = hypot(2 + 2, 4 + 2) * 2
    from sim.layouts import load_layout
    env = _maze(layout=load_layout(LAB, cell_size=2.0), n_rangefinders=4, render_mode="rgb_array", width=64, height=48)
    rmax = np.hypot(4, 6) * 2
    assert env.range_max == pytest.approx(rmax) and env.range_noise.z_max == pytest.approx(rmax)
    o = env.observation_space
    assert o.dtype == np.float64 and o.low.tolist() == [0, 0, -20, -20, -np.pi, 0, 0, 0, 0]
    assert o.high.tolist() == pytest.approx([8, 4, 20, 20, np.pi] + [rmax] * 4)
    assert (env._renderer.width, env._renderer.height) == (64, 48)


def test_maze_refusals_with_their_messages():
    for kw, msg in (({"frame_skip": 0}, "frame_skip must be an integer >= 1, got 0"),
                    ({"frame_skip": 2.0}, "frame_skip must be an integer >= 1, got 2.0"),
                    ({"slip": 1.01}, "slip must be a probability in [0, 1], got 1.01"),
                    ({"slip": -0.01}, "slip must be a probability in [0, 1], got -0.01"),
                    ({"slip": "0.1"}, "slip must be a probability in [0, 1], got '0.1'"),
                    ({"render_mode": "human"}, "render_mode must be None or one of ['rgb_array'], got 'human'"),
                    ({"reward_move": float("inf")}, "reward_move must be a finite number, got inf"),
                    ({"reward_stay": float("nan")}, "reward_stay must be a finite number, got nan"),
                    ({"reward_bump": float("-inf")}, "reward_bump must be a finite number, got -inf"),
                    ({"reward_goal": float("nan")}, "reward_goal must be a finite number, got nan")):
        with pytest.raises(ValueError, match="^" + re.escape(msg) + "$"):
            _maze(layout="grid3x3", **kw)
    assert _maze(layout="grid3x3", slip=1).slip == 1.0 and _maze(layout="grid3x3", slip=0.0).slip == 0.0


def test_maze_move_and_settle_split():
    # 60% of the substeps drive, the rest settle: 20 -> 12 + 8, 7 -> round(4.2) = 4 + 3, 1 -> 1 + 0
    for fs, move in ((20, 12), (7, 4), (1, 1)):
        env = _maze(layout="grid3x3", frame_skip=fs)
        assert (env._n_move, env._n_settle, env._t_move) == (move, fs - move, pytest.approx(0.02 * move))
        env.reset(seed=0)
        obs, r, term, trunc, info = env.step(2)
        assert env.data.time == pytest.approx(0.02 * fs) and not trunc and "unstable" not in info


def test_maze_reset_observation_by_hand():
    env = _maze(layout="grid3x3")
    obs, info = env.reset(seed=0)
    # the start (0, 0) is at (0.5, 2.5): east 2.5 to the outer wall, north and west 0.5, south 2.5, the
    # diagonals to a corner half a cell away (south-east: the centre obstacle's corner at (1, 2))
    ranges = [2.5, R2, 0.5, R2, 0.5, R2, 2.5, R2]
    assert obs.tolist() == pytest.approx([0.5, 2.5, 0.0, 0.0, 0.0] + ranges, abs=1e-9)
    assert info["cell"] == (0, 0) and info["ranges"].tolist() == pytest.approx(ranges, abs=1e-9)
    info["ranges"][:] = -1.0  # a copy
    assert env.reset(seed=0)[1]["ranges"].tolist() == pytest.approx(ranges, abs=1e-9)
    assert env.reset(seed=0, options={"start": None})[1]["cell"] == (0, 0)
    obs, info = env.reset(options={"start": (2.0, 0)})  # numbers as a (row, col) are taken as ints
    assert info["cell"] == (2, 0) and obs[:2].tolist() == [0.5, 0.5]


def test_maze_reset_after_steps_starts_over():
    env = _maze(layout="grid3x3")
    first = env.reset(seed=0)[0]
    for a in (2, 3, 2):
        env.step(a)
    obs, info = env.reset(seed=0)
    assert obs.tolist() == first.tolist() and env.data.time == 0.0 and info["cell"] == (0, 0)
    assert env.step(0)[1] == -5.0  # staying in the start, not the cell left behind


def test_maze_start_by_square_and_the_refusals():
    env = _maze()
    obs, info = env.reset(options={"start": "D"})  # old_town's D is the cell (5, 5)
    assert info["cell"] == (5, 5) and obs[:2].tolist() == [5.5, 5.5]
    for start, msg in (("Q", "options['start']='Q' names no square of layout 'old_town'"),
                       ((0, 0), "options['start']=(0, 0) must be a free (row, col) of layout 'old_town'"),
                       ((1,), "options['start']=(1,) must be a free (row, col) of layout 'old_town'"),
                       ((1, 1, 0), "options['start']=(1, 1, 0) must be a free (row, col) of layout 'old_town'")):
        with pytest.raises(ValueError, match="^" + re.escape(msg) + "$"):
            env.reset(options={"start": start})


def test_maze_step_lands_on_the_centre_and_senses_there():
    env = _maze(layout="grid3x3")
    env.reset(seed=0)
    obs, r, term, trunc, info = env.step(np.int64(2))  # east to (0, 1), centre (1.5, 2.5)
    x, y = obs[0], obs[1]
    assert abs(x - 1.5) < 0.002 and abs(y - 2.5) < 1e-6 and abs(obs[4]) < 1e-3
    assert (r, term, trunc, info["cell"], info["move"]) == (-1.0, False, False, (0, 1), 2) and type(r) is float
    # the ranges belong to the pose the step reports: east to x = 3, north to y = 3, west to 0, south to the
    # obstacle's top y = 2; north-east and north-west to the outer wall half a cell up
    assert obs[[5, 7, 9, 11]].tolist() == pytest.approx([3 - x, 3 - y, x, y - 2], abs=1e-6)
    assert obs[[6, 8]].tolist() == pytest.approx([R2] * 2, abs=3e-3)
    assert info["ranges"].tolist() == obs[5:].tolist()


def test_maze_headings_and_the_shorter_turn():
    env = _maze(layout="grid3x3")
    env.reset(seed=0)
    assert env.step(3)[0][4] == pytest.approx(-np.pi / 2, abs=3e-3)  # south: yaw -pi/2
    env.step(3)                                                   # south again, to (2, 0)
    obs, r, *_ = env.step(4)  # west into the outer wall: from -pi/2 the shorter turn is clockwise, to -pi
    assert r == -5.0 and obs[4] < -2.0
    obs = env.step(0)[0]      # staying keeps the heading: the turn goes on towards -pi
    assert obs[4] < -3.0
    obs = env.step(1)[0]      # north, to (1, 0)
    assert obs[4] == pytest.approx(np.pi / 2, abs=3e-3)


def test_maze_observed_yaw_stays_wrapped():
    env = _maze(layout="grid3x3")
    env.reset(seed=0)
    for a in (3, 3, 4, 2, 2, 4):
        env.step(a)
    obs = env.step(4)[0]  # the second turn to the west overshoots: MuJoCo's yaw goes past pi
    assert env.data.qpos[2] > np.pi and obs[4] == pytest.approx(env.data.qpos[2] - 2 * np.pi)
    assert env.observation_space.contains(obs)


def test_maze_rewards_by_kind():
    env = _maze(layout="grid3x3", reward_move=-0.5, reward_stay=-3.0, reward_bump=-2.0, reward_goal=50.0)
    env.reset(seed=0)
    got = [env.step(a)[1:4] for a in (0, 1, 4, 2, 2, 3)]
    assert got == [(-3.0, False, False), (-2.0, False, False), (-2.0, False, False), (-0.5, False, False),
                   (-0.5, False, False), (-0.5, False, False)]
    obs, r, term, trunc, info = env.step(3)  # (1, 2) -> the goal (2, 2)
    assert (r, term, trunc, info["cell"]) == (50.0, True, False, (2, 2))


def test_maze_slip_follows_the_seed():
    from sim.layouts import left_of, right_of
    env = _maze(layout="random:5x5:2", slip=0.3)
    env.reset(seed=11)
    rng = np.random.default_rng(11)  # exact ranges: the slip's draws are the only ones
    seen = set()
    for k in range(60):
        a = (0, 1, 2, 3, 4)[k % 5]
        if a:
            u = rng.random()
            # u < 0.15: 90 degrees left; 0.15 <= u < 0.3: right; else as commanded
            want = left_of(a) if u < 0.15 else right_of(a) if u < 0.3 else a
            seen.add("left" if u < 0.15 else "right" if u < 0.3 else "straight")
        else:
            want = 0  # staying never slips and draws nothing
        _, _, term, _, info = env.step(a)
        assert info["move"] == want, k
        if term:
            env.reset()
    assert seen == {"left", "right", "straight"}


def test_maze_range_noise_is_drawn_from_the_seed():
    from sim.range_noise import BeamNoise
    kw = dict(sigma_hit=0.1, p_short=0.1, lambda_short=2.0, p_max=0.05, p_rand=0.05)
    env = _maze(layout="grid3x3", **{f"range_{k}": v for k, v in kw.items()})
    n = env.range_noise
    assert (n.sigma_hit, n.p_short, n.lambda_short, n.p_max, n.p_rand) == (0.1, 0.1, 2.0, 0.05, 0.05) and not env._exact_ranges
    obs, info = env.reset(seed=5)
    want = BeamNoise(**kw, z_max=np.hypot(5, 5)).sample(info["ranges"], np.random.default_rng(5))
    assert obs[5:].tolist() == want.tolist() and obs[5:].tolist() != info["ranges"].tolist()


def test_maze_velocities_clamp_to_the_box():
    env = _maze(layout="grid3x3")
    env.reset(seed=0)
    for v, want in (([25.0, -30.0], [20.0, -20.0]), ([5.0, -30.0], [5.0, -20.0]), ([-25.0, 3.0], [-20.0, 3.0]),
                    ([20.0, -20.0], [20.0, -20.0])):
        env.data.qvel[:2] = v
        assert env._obs()[2:4].tolist() == want


def test_maze_unstable_step_by_hand():
    from sim.layouts import EAST
    env = _maze(layout="grid3x3")
    env.reset(seed=0)
    env.step(EAST)  # one step in (t = 0.4): MuJoCo resets the clock to 0, so the step ends at 0.4 < 0.4 + dt/2
    env.data.qvel[:] = 1e300
    obs, r, term, trunc, info = env.step(3)
    assert (r, term, trunc, info["unstable"], info["move"]) == (0.0, False, True, True, 3)
    # MuJoCo reset the state: the robot is back on the start cell, and the ranges are sensed there
    assert info["cell"] == (0, 0) and env._cell == (0, 0) and info["ranges"].tolist() == pytest.approx(obs[5:].tolist())
    assert obs[5:].tolist() == pytest.approx([2.5, R2, 0.5, R2, 0.5, R2, 2.5, R2], abs=1e-6)


def test_maze_close_drops_the_renderer():
    env = _maze(layout="grid3x3", render_mode="rgb_array")
    env.close()
    assert env._renderer is None and env.render() is None
    env.close()


def test_cart_sensor_choice_and_its_reading():
    env = _cart(sensor="beacon")
    assert (env.sensor.bx, env.sensor.by, env.sensor.sigma) == (0.2, 0.3, 0.05)  # cart.xml's beacon site
    assert _cart(sensor_kwargs={"sigma": 0.2}).sensor.sigma == 0.2
    env = _cart()
    obs, info = env.reset(seed=2, options={"x0": 0.4})
    # the reset's only draw: z = x + 0.05 * N(0, 1)
    assert info["measurement"].tolist() == [0.4 + 0.05 * np.random.default_rng(2).standard_normal()]


def test_cart_model_file_and_render_mode_are_used(tmp_path):
    from sim.worlds import model_path
    text = model_path("cart.xml").read_text().replace('ctrlrange="-10 10"', 'ctrlrange="-4 5"')
    (tmp_path / "cart.xml").write_text(text.replace('range="-2 2"', 'range="-1.5 1.5"'))
    env = _cart(model_file=str(tmp_path / "cart.xml"), amplitude=1.5, render_mode="rgb_array")
    assert env.action_space.low.tolist() == [-4.0] and env.action_space.high.tolist() == [5.0]
    assert env.observation_space.high.tolist() == [1.5, 10, 1.5, 10] and env.render_mode == "rgb_array"
    with pytest.raises(ValueError, match=re.escape("action must be one finite force in [-4.0, 5.0] N, got [5.5]")):
        env.step([5.5])


def test_cart_waypoints_before_any_reset_and_a_word_for_an_action():
    # before the first reset the waypoint target rests at 0
    assert _cart(target="waypoints").target_at(7.3) == (0.0, 0.0)
    env = _cart()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=re.escape("could not convert string to float: 'push'")):
        env.step("push")


def test_maze_step_refuses_with_the_message_on_both_paths():
    env = _maze(layout="grid3x3")
    env.reset(seed=0)
    # an int or numpy integer out of range takes the fast path's check; anything else the full one
    for a, text in ((5, "5 (int)"), (np.int64(7), "np.int64(7) (int64)"), (-1, "-1 (int)"), (1.5, "1.5 (float)"),
                    (np.array(9), "9 (int)")):
        with pytest.raises(ValueError, match="^" + re.escape(f"action must be an integer in [0, 4] (Discrete(5)), got {text}") + "$"):
            env.step(a)
    assert env.step(np.array(4))[4]["move"] == 4  # a 0-d integer array is an action


def test_maze_before_any_reset_stands_on_the_start_facing_east():
    env = _maze(layout="grid3x3")
    obs, r, term, trunc, info = env.step(0)
    assert (r, info["cell"]) == (-5.0, (0, 0)) and abs(obs[4]) < 1e-9


def test_maze_reset_faces_east_again():
    env = _maze(layout="grid3x3")
    env.reset(seed=0)
    env.step(3)  # south: heading -pi/2
    env.reset(seed=0)
    obs = env.step(0)[0]  # staying right after a reset keeps the reset's yaw 0
    assert obs[4] == 0.0


def test_maze_steps_at_2_m_cells():
    from sim.layouts import load_layout
    env = _maze(layout=load_layout(LAB, cell_size=2.0), n_rangefinders=4)
    obs, info = env.reset(seed=0)
    assert obs[:2].tolist() == [1.0, 3.0] and obs[5:].tolist() == pytest.approx([5.0, 1.0, 1.0, 3.0])
    obs, r, term, trunc, info = env.step(2)  # east to (0, 1), centre (1.5 s, 1.5 s) = (3, 3)
    assert abs(obs[0] - 3.0) < 0.005 and abs(obs[1] - 3.0) < 1e-6 and (r, info["cell"]) == (-1.0, (0, 1))
    obs, r, term, trunc, info = env.step(3)  # south: (1, 1) is a wall, a bump
    assert (r, info["cell"]) == (-5.0, (0, 1))


def test_maze_steps_raise_no_mujoco_warning():
    # the settle phase zeroes the commands: MuJoCo would otherwise warn of bad controls and zero them itself
    env = _maze(layout="grid3x3")
    env.reset(seed=0)
    for a in (2, 3, 0, 1, 4, 2):
        env.step(a)
    assert [w.number for w in env.data.warning] == [0] * len(env.data.warning)
