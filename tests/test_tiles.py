"""Tile coding and the linear agents: active features, sharing by closeness, hashing, wrapping, the
one-tiling equivalence with tabular SARSA, true online SARSA(λ) against its forward view; then the
coder's, the wrapper's and tiles_for's contract case by case (hand-worked tiles, boundaries, whole
messages), for the module's mutation tests."""

import math
import re
import warnings

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from learning import SARSA, EpsilonGreedy, Greedy, train
from learning.linear import LinearSARSA, LinearSARSALambda, LinearTrueOnlineSARSALambda
from sim.discretize import box_bins
from sim.tiles import TileCoder, TileObservation, tiles_for


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-5, 5), min_size=2, max_size=2), st.sampled_from([1, 2, 4, 8, 16]))
def test_law_each_point_activates_exactly_one_tile_per_tiling(x, n):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        coder = TileCoder([-1.0, -2.0], [1.0, 3.0], [4, 6], n)
    f = coder(np.array(x))
    assert f.shape == (n,) and len(set(f.tolist())) == n
    per = coder.per_tiling
    assert all(t * per <= f[t] < (t + 1) * per for t in range(n))  # tiling t's own range
    assert coder.n_features == n * 5 * 7


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 0.99), st.floats(0.0, 1.0))
def test_law_points_share_tiles_in_proportion_to_their_closeness(x, frac):
    # 1-D, 8 tilings of tile width 0.25: the tilings' boundaries lie every 0.25/8 apart, so two
    # points d apart are split by floor or ceil of d / (0.25/8) tilings
    coder = TileCoder([0.0], [2.0], [8], 8)
    width = 0.25
    d = frac * width
    a, b = coder(np.array([x])), coder(np.array([x + d]))
    shared = int((a == b).sum())
    k = d / (width / 8)
    # within rounding of a whole number of spacings, the far point may land either side of a boundary
    assert 8 - math.ceil(k + 1e-9) <= shared <= 8 - math.floor(k - 1e-9)
    if abs(k - round(k)) > 1e-9:
        assert 8 - math.ceil(k) <= shared <= 8 - math.floor(k)
    if d == 0:
        assert shared == 8


def test_the_offsets_are_the_asymmetric_ones():
    coder = TileCoder([0, 0, 0], [1, 1, 1], [2, 2, 2], 16)
    # tiling t is displaced by t (1, 3, 5) / 16 of a tile
    assert coder.offsets[1] == pytest.approx([1 / 16, 3 / 16, 5 / 16])
    assert coder.offsets[7] == pytest.approx([7 / 16, (21 / 16) % 1, (35 / 16) % 1])
    # by hand, one dimension of 4 tiles over [0, 1] and 2 tilings: x = 0.3 is tile 1 of tiling 0
    # (0.3 · 4 = 1.2) and tile floor(1.2 + 0.5) = 1 of tiling 1; x = 0.4: tiles 1 and 2
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        c = TileCoder([0.0], [1.0], [4], 2)
    assert c(np.array([0.3])).tolist() == [1, 5 + 1] and c(np.array([0.4])).tolist() == [1, 5 + 2]


def test_a_batch_is_coded_like_its_points():
    coder = TileCoder([-1.2, -0.07], [0.6, 0.07], [8, 8], 8)
    X = np.random.default_rng(0).uniform([-1.2, -0.07], [0.6, 0.07], size=(50, 2))
    assert np.array_equal(coder(X), np.stack([coder(x) for x in X]))


def test_an_angle_wraps_round():
    coder = TileCoder([-math.pi], [math.pi], [8], 8, wrap=[True])
    # just either side of ±π: only tiling 0, whose boundary lies on the seam, tells them apart
    assert (coder(np.array([math.pi - 1e-9])) == coder(np.array([-math.pi + 1e-9]))).sum() == 7
    assert coder.per_tiling == 8  # no extra tile: the tiles go round
    assert np.array_equal(coder(np.array([0.3])), coder(np.array([0.3 + 2 * math.pi])))


def test_hash_collisions_are_counted_with_a_warning():
    coder = TileCoder([0.0, 0.0], [1.0, 1.0], [10, 10], 8, hash_size=64)
    X = np.random.default_rng(1).random((500, 2))
    with pytest.warns(UserWarning, match="hash table is full"):
        f = coder(X)
    assert f.max() < 64 and coder.collisions > 0 and coder.n_features == 64
    before = coder.collisions
    coder(X)  # tiles seen before keep their index (those that collided hash the same way again)
    assert coder.collisions >= before
    roomy = TileCoder([0.0, 0.0], [1.0, 1.0], [10, 10], 8, hash_size=10_000)
    g = roomy(X)
    assert roomy.collisions == 0 and len(np.unique(g)) == len(np.unique(TileCoder([0, 0], [1, 1], [10, 10], 8)(X)))


@pytest.mark.parametrize("kwargs, message", [
    (dict(low=[0.0, 1.0], high=[1.0, 1.0], tiles=[4, 4]), "dimension 1: low 1.0 must be < high 1.0"),
    (dict(low=[0.0], high=[1.0], tiles=[4], n_tilings=6), "n_tilings must be a power of 2"),
    (dict(low=[0.0], high=[np.inf], tiles=[4]), "finite bounds"),
    (dict(low=[0.0, 0.0], high=[1.0, 1.0], tiles=[4]), "one length"),
])
def test_bad_coders_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        TileCoder(**kwargs)


def test_features_for_the_wrong_dimensions_are_refused():
    coder = TileCoder([0.0, 0.0], [1.0, 1.0], [4, 4], 8)
    with pytest.raises(ValueError, match="2 dimensions; got an observation of shape"):
        coder(np.zeros(3))
    with pytest.raises(ValueError, match="3 dimensions of tiles, the world has 2"):
        tiles_for(gym.make("MountainCar-v0"), "tiles:8x8x8", 8)


def test_the_cli_refuses_bad_tiles_in_one_line(capsys, tmp_path):
    from testbed.cli import main
    for args, message in ((["--tilings", "6"], "--tilings = 6: must be a power of 2"),
                          (["--features", "tiles:8x8x8"], "3 dimensions of tiles, the world has 2"),
                          (["--features", "tiles:8x8", "--algorithm", "monte-carlo"], "no linear version"),
                          (["--alpha", "1.5", "--features", "none"], "tabular agents need alpha in (0, 1]")):
        code = main(["learn", "--env", "MountainCar-v0", "--features", "tiles:8x8", *args, "--quiet",
                     "--out", str(tmp_path / "o")])
        err = capsys.readouterr().err
        assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_one_tiling_over_the_binnings_grid_is_tabular_sarsa_bit_for_bit():
    low, high = [-1.3, -0.08], [0.7, 0.08]  # wider than MountainCar reaches: no point on the top edge
    binned = box_bins(gym.make("MountainCar-v0"), bins=[8, 8], low=low, high=high)
    tiled = TileObservation(gym.make("MountainCar-v0"), tiles=[8, 8], n_tilings=1, low=low, high=high)
    tab = SARSA(64, 3, alpha=0.3, gamma=0.99, policy=EpsilonGreedy(0.1), seed=5)
    lin = LinearSARSA(tiled.coder.n_features, 3, n_tilings=1, alpha=0.3, gamma=0.99, policy=EpsilonGreedy(0.1), seed=5)
    a = train(binned, tab, 6, seed=3)
    b = train(tiled, lin, 6, seed=3)
    assert np.array_equal(a.lengths, b.lengths) and np.array_equal(a.returns, b.returns)
    # the same values, cell for cell: the tile (r, c) of a 9 x 9 grid is the bin (r, c) of the 8 x 8 one
    rows, cols = np.divmod(np.arange(64), 8)
    assert np.array_equal(lin.q[rows * 9 + cols], tab.q)


def _forward_view_weights(X, rewards, alpha, gamma, lam, d, n_actions):
    """The online λ-return algorithm (the book's §12.4) on one episode of binary features X[t]
    (d x n_actions indicator of (S_t, A_t)), terminal after the last reward: at each horizon h the
    weights are recomputed from the start with the truncated λ-returns G^λ_{t:h}, whose n-step
    returns bootstrap with the online weights w_{t+n−1} (horizon t+n−1's last)."""
    T = len(rewards)
    online = [np.zeros((d, n_actions))]  # w_0, w_1, …: each horizon's final weights

    def G(t, n):
        g = sum(gamma ** k * rewards[t + k] for k in range(n))
        if t + n < T:  # not past the terminal state
            g += gamma ** n * float((online[t + n - 1] * X[t + n]).sum())
        return g

    for h in range(1, T + 1):
        w = np.zeros((d, n_actions))
        for t in range(h):
            m = h - t  # the returns available from t within the horizon
            lam_ret = (1 - lam) * sum(lam ** (n - 1) * G(t, n) for n in range(1, m)) + lam ** (m - 1) * G(t, m)
            w = w + alpha * (lam_ret - float((w * X[t]).sum())) * X[t]
        online.append(w)
    return online[-1]


def test_true_online_sarsa_lambda_is_its_forward_view():
    rng = np.random.default_rng(2)
    d, A, n_tilings = 6, 2, 2
    T = 7
    states = [np.sort(rng.choice(d, size=n_tilings, replace=False)) for _ in range(T + 1)]
    actions = rng.integers(A, size=T + 1)
    rewards = rng.normal(size=T)
    alpha, gamma, lam = 0.6, 0.9, 0.7
    agent = LinearTrueOnlineSARSALambda(d, A, n_tilings=n_tilings, alpha=alpha, gamma=gamma, lam=lam,
                                        policy=Greedy(), seed=0)
    agent.begin_episode()
    for t in range(T):
        done = t == T - 1
        agent.update(states[t], int(actions[t]), float(rewards[t]), states[t + 1], int(actions[t + 1]), done, False)
    X = []
    for t in range(T):
        x = np.zeros((d, A))
        x[states[t], actions[t]] = 1.0
        X.append(x)
    expected = _forward_view_weights(X, rewards, alpha / n_tilings, gamma, lam, d, A)
    assert agent.q == pytest.approx(expected, abs=1e-12)


def test_sarsa_lambda_at_zero_is_one_step_sarsa():
    env = TileObservation(gym.make("MountainCar-v0"), tiles=[4, 4], n_tilings=4)
    one = LinearSARSA(env.coder.n_features, 3, n_tilings=4, alpha=0.5, gamma=1.0, policy=EpsilonGreedy(0.05), seed=1)
    lam0 = LinearSARSALambda(env.coder.n_features, 3, n_tilings=4, alpha=0.5, gamma=1.0, lam=0.0,
                             policy=EpsilonGreedy(0.05), seed=1)
    a, b = train(env, one, 3, seed=0, max_steps=300), train(env, lam0, 3, seed=0, max_steps=300)
    assert np.array_equal(a.lengths, b.lengths) and one.q == pytest.approx(lam0.q, abs=1e-12)


def test_a_linear_agent_saves_and_loads_with_its_world(tmp_path):
    from learning import load_agent
    env = tiles_for(gym.make("MountainCar-v0"), "tiles:4x4", 4)
    agent = LinearSARSALambda(env.observation_space.nvec[0], 3, n_tilings=4, alpha=0.5, lam=0.9, seed=3)
    train(env, agent, 2, seed=0, max_steps=100)
    path = agent.save(tmp_path / "mc.npz", env=env)
    back = load_agent(path, env)
    assert np.array_equal(back.q, agent.q) and back.lam == 0.9 and back.n_tilings == 4
    with pytest.raises(ValueError, match="Q-table is"):
        load_agent(path, tiles_for(gym.make("MountainCar-v0"), "tiles:8x8", 4))


# --- the coder's contract, case by case (each value worked by hand) ---------------------------------

class Plain(gym.Env):
    """An env made without gym.make (so with no spec) whose observation space is ``space``."""

    def __init__(self, space):
        self.observation_space = space
        self.action_space = gym.spaces.Discrete(2)


def _box(low, high):
    return gym.spaces.Box(np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64), dtype=np.float64)


def test_one_tile_per_dimension_is_a_coder():
    # 1 tile over [0, 1], 4 tilings displaced by t/4: x = 0.6 is floor(0.6, 0.85, 1.1, 1.35) = 0, 0, 1, 1
    # of the 2 tiles of each tiling; x = 0.3 is floor(0.3, 0.55, 0.8, 1.05) = 0, 0, 0, 1
    coder = TileCoder([0.0], [1.0], [1], 4)
    assert coder.per_tiling == 2 and coder.n_features == 8
    assert coder([0.6]).tolist() == [0, 2, 5, 7] and coder([0.3]).tolist() == [0, 2, 4, 7]


def test_the_defaults_are_8_tilings_without_wrapping_or_hashing():
    coder = TileCoder([0.0, 0.0], [1.0, 1.0], [4, 4])
    assert coder.n_tilings == 8 and coder.n_features == 8 * 25 and coder.hash_size is None
    assert coder.wrap.tolist() == [False, False] and coder.wrap.dtype == bool


def test_a_non_square_grid_ravels_row_major():
    # tiles (2, 3) over the unit square, one tiling: 3 x 4 tiles, strides (4, 1); (0.75, 0.5) is tile
    # (floor 1.5, floor 1.5) = (1, 1), index 5; the top corner is the extra tile (2, 3), index 11
    coder = TileCoder([0.0, 0.0], [1.0, 1.0], [2, 3], 1)
    assert coder.strides.tolist() == [4, 1] and coder.per_tiling == 12
    assert coder([0.75, 0.5]).tolist() == [5] and coder([1.0, 1.0]).tolist() == [11]
    assert coder([0.25, 0.9]).tolist() == [0 * 4 + 2] and coder([0.9, 0.1]).tolist() == [1 * 4 + 0]


@pytest.mark.parametrize("args, kwargs, message", [
    (([], [], []), {}, "low, high and tiles must be 1-D of one length (the dimensions), got (0,), (0,) and (0,)"),
    (([0.0], [1.0], [0]), {}, "tiles must be integers >= 1 per dimension, got [0]"),
    (([0.0], [1.0], [2.5]), {}, "tiles must be integers >= 1 per dimension, got [2.5]"),
    (([None], [1.0], [4]), {}, "tile coding needs finite bounds, got low [nan], high [1.0]"),  # a JSON null
    (([0.0], [None], [4]), {}, "tile coding needs finite bounds, got low [0.0], high [nan]"),
    (([0.0], [1.0], [4], 8), dict(hash_size=0), "hash_size must be an integer >= 1, got 0"),
    (([0.0], [1.0], [4], 8), dict(hash_size=2.5), "hash_size must be an integer >= 1, got 2.5"),
    (([0.0], [1.0], [4], 8), dict(hash_size="64"), "hash_size must be an integer >= 1, got '64'"),
])
def test_bad_coders_are_refused_with_the_whole_message(args, kwargs, message):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # 8 tilings for 1 dimension
        with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
            TileCoder(*args, **kwargs)


def test_a_missing_reading_is_refused_by_name():
    coder = TileCoder([0.0, 0.0], [1.0, 1.0], [4, 4], 8)
    for x in ([0.5, None], [0.5, math.nan], [[0.5, 0.5], [math.inf, 0.5]]):
        with pytest.raises(ValueError, match="^tile coding needs finite observations$"):
            coder(x)


def test_too_few_tilings_warn_at_the_boundary():
    # the book's advice: at least 4 x the dimensions; exactly 4 d, and a single tiling, do not warn
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        TileCoder([0.0, 0.0], [1.0, 1.0], [4, 4], 8)
        TileCoder([0.0, 0.0], [1.0, 1.0], [4, 4], 1)
        TileCoder([0.0], [1.0], [4], 4)
    for lows, n in (([0.0, 0.0], 4), ([0.0], 2)):
        d = len(lows)
        message = (f"{n} tilings for {d} dimensions: the book advises at least 4 x the dimensions, and a "
                   "power of 2")
        with pytest.warns(UserWarning, match=f"^{re.escape(message)}$"):
            TileCoder(lows, [1.0] * d, [4] * d, n)


# mutmut's trampoline wraps each method (functools.wraps leaves __wrapped__), and its frames then sit
# between the caller and the warning: the caller's line cannot be checked under it
_WRAPPED = hasattr(TileCoder.__init__, "__wrapped__")


@pytest.mark.skipif(_WRAPPED, reason="the methods are wrapped: extra frames between the caller and warn")
def test_the_warnings_name_the_callers_line():
    with pytest.warns(UserWarning, match="tilings for 2 dimensions") as rec:
        TileCoder([0.0, 0.0], [1.0, 1.0], [4, 4], 2)
    assert rec[0].filename == __file__
    coder = TileCoder([0.0], [1.0], [8], 1, hash_size=1)
    with pytest.warns(UserWarning, match="hash table is full") as rec:
        coder([[0.1], [0.9]])
    assert rec[0].filename == __file__


def test_the_hash_table_hands_out_indices_in_order_then_shares_them():
    # 8 tiles over [0, 1], one tiling: x is raw tile floor(8x). Three slots: raw tiles 0, 2 and 7
    # get 0, 1 and 2 as they come, and keep them; then the table is full and raw tile 4 shares
    # hash(4) % 3 = 1, raw tile 5 shares 5 % 3 = 2 (an int hashes to itself), each lookup counted
    coder = TileCoder([0.0], [1.0], [8], 1, hash_size=3)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        got = [coder([x])[0] for x in (0.05, 0.3, 0.05, 0.9, 0.3)]
        assert got == [0, 1, 0, 2, 1] and coder.collisions == 0 and not caught
        assert coder([0.55]).tolist() == [1] and coder.collisions == 1
        assert coder([0.7]).tolist() == [2] and coder.collisions == 2
        assert coder([0.55]).tolist() == [1] and coder.collisions == 3  # still not in the table: counted again
        assert coder([0.9]).tolist() == [2] and coder.collisions == 3  # a tile of the table is no collision
    message = ("the tile coder's hash table is full (3 tiles): new tiles now share indices (coder.collisions "
               "counts them)")
    assert [str(w.message) for w in caught] == [message]  # once, at the first collision
    f = coder(np.array([[0.05], [0.55], [0.9]]))
    assert f.dtype == np.int64 and f.shape == (3, 1) and f.tolist() == [[0], [1], [2]]
    assert np.arange(3)[coder([0.3])].tolist() == [1]  # the indices index an array


def test_a_hash_table_of_one_index_is_allowed():
    coder = TileCoder([0.0], [1.0], [4], 1, hash_size=1)
    assert coder.n_features == 1 and coder([0.1]).tolist() == [0]
    with pytest.warns(UserWarning, match="hash table is full"):
        assert coder([0.9]).tolist() == [0]
    assert coder.collisions == 1


def test_the_spec_is_plain_json_and_rebuilds_the_coder():
    import json
    coder = TileCoder([-1, 0], [1, 2], [4, 3], 8, wrap=[0, 1], hash_size=None)
    spec = coder.spec()
    # the same text whatever types the bounds and the wrap flags came as
    assert json.dumps(spec) == ('{"type": "tiles", "low": [-1.0, 0.0], "high": [1.0, 2.0], "tiles": [4, 3], '
                                '"n_tilings": 8, "wrap": [false, true], "hash_size": null}')
    assert json.dumps(TileCoder([0.0], [1.0], [4], 4, hash_size=16).spec()) == (
        '{"type": "tiles", "low": [0.0], "high": [1.0], "tiles": [4], "n_tilings": 4, "wrap": [false], '
        '"hash_size": 16}')
    again = TileCoder(**{k: v for k, v in spec.items() if k != "type"})
    X = np.random.default_rng(4).uniform([-1.0, 0.0], [1.0, 2.0], size=(20, 2))
    assert np.array_equal(again(X), coder(X)) and again.per_tiling == 5 * 3


# --- the wrapper ---------------------------------------------------------------------------------------

def test_the_wrapper_defaults_to_8_tilings_over_the_spaces_bounds():
    env = TileObservation(gym.make("MountainCar-v0"), tiles=4)
    assert env.coder.n_tilings == 8 and env.observation_space == gym.spaces.MultiDiscrete([200] * 8)
    assert env.coder.low.tolist() == pytest.approx([-1.2, -0.07]) and env.dims == [0, 1]


def test_the_wrapper_codes_the_chosen_dimensions_in_their_order():
    # 4 tiles over [0, 1], one tiling: 0.8 is tile 3 and 0.1 tile 0; dims (2, 0) ravel as 3 * 5 + 0
    env = TileObservation(Plain(_box([0, 0, 0], [1, 1, 1])), tiles=4, n_tilings=1, dims=[2])
    assert env.observation(np.array([0.1, 0.2, 0.8])).tolist() == [3]
    env = TileObservation(Plain(_box([0, 0, 0], [1, 1, 1])), tiles=4, n_tilings=1, dims=(2, 0))
    assert env.observation([0.1, 0.2, 0.8]).tolist() == [15] and env.dims == [2, 0]
    assert env.discretizer_spec == {"type": "tiles", "low": [0.0, 0.0], "high": [1.0, 1.0], "tiles": [4, 4],
                                    "n_tilings": 1, "wrap": [False, False], "hash_size": None, "dims": [2, 0]}


def test_the_wrapper_hands_on_wrap_and_hash_size():
    env = TileObservation(Plain(_box([0, 0, 0], [1, 1, 1])), tiles=4, n_tilings=1, wrap=[True, False, False],
                          hash_size=64)
    assert env.coder.per_tiling == 4 * 5 * 5 and env.coder.wrap.tolist() == [True, False, False]
    assert env.coder.hash_size == 64 and env.observation_space == gym.spaces.MultiDiscrete([64])


@pytest.mark.parametrize("space, kwargs, message", [
    (gym.spaces.Discrete(3), {}, "tile coding needs a 1-D Box observation, got Discrete(3)"),
    (gym.spaces.Box(0.0, 1.0, (2, 2), dtype=np.float64), {},
     "tile coding needs a 1-D Box observation, got Box(0.0, 1.0, (2, 2), float64)"),
    (_box([0, 0], [1, 1]), dict(dims=[2]), "dims [2]: the observation has 2 dimensions"),
    (_box([0, 0], [1, 1]), dict(dims=[-1]), "dims [-1]: the observation has 2 dimensions"),
    (_box([0, 0], [1, np.inf]), {},
     "the observation's bounds over dims [0, 1] are not finite ([0.0, 0.0], [1.0, inf]): give low and high"),
    (_box([0, 0], [1, 1]), dict(low=[None, 0.0]),
     "the observation's bounds over dims [0, 1] are not finite ([nan, 0.0], [1.0, 1.0]): give low and high"),
    (_box([0, 0], [1, 1]), dict(high=[1.0, None]),
     "the observation's bounds over dims [0, 1] are not finite ([0.0, 0.0], [1.0, nan]): give low and high"),
])
def test_the_wrapper_refuses_what_it_cannot_code(space, kwargs, message):
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        TileObservation(Plain(space), tiles=4, n_tilings=8, **kwargs)


# --- tiles_for: the worlds ---------------------------------------------------------------------------

def test_tiles_for_records_its_spec_and_hands_on_tilings_and_hash_size():
    from sim.discretize import discretize
    env = tiles_for(gym.make("MountainCar-v0"), "tiles:4x4", 16, hash_size=64)
    assert env.discretizer_spec == {"type": "tiles", "features": "tiles:4x4", "n_tilings": 16, "hash_size": 64}
    assert env.coder.n_tilings == 16 and env.coder.hash_size == 64
    assert env.observation_space == gym.spaces.MultiDiscrete([64] * 16)
    again = discretize(gym.make("MountainCar-v0"), env.discretizer_spec)
    assert again.coder.spec() == env.coder.spec()


@pytest.mark.parametrize("make, spec, message", [
    (lambda: gym.make("MountainCar-v0"), "bins:8x8", "features must be tiles:AxB…, got 'bins:8x8'"),
    (lambda: gym.make("MountainCar-v0"), "tiles:8xa",
     "features 'tiles:8xa': the tiles per dimension must be integers, as in tiles:8x8"),
    (lambda: gym.make("MountainCar-v0"), "tiles:8x8x8",
     "features tiles:8x8x8: 3 dimensions of tiles, the world has 2 (the observation's dimensions)"),
    (lambda: gym.make("FrozenLake-v1"), "tiles:8",
     "features tiles:8: tile coding needs a 1-D Box observation, FrozenLake-v1 has Discrete(16)"),
    (lambda: Plain(gym.spaces.Discrete(3)), "tiles:8",
     "features tiles:8: tile coding needs a 1-D Box observation, the env has Discrete(3)"),
    (lambda: Plain(gym.spaces.Box(0.0, 1.0, (2, 2), dtype=np.float64)), "tiles:8x8",
     "features tiles:8x8: tile coding needs a 1-D Box observation, the env has Box(0.0, 1.0, (2, 2), float64)"),
    (lambda: gym.make("testbed/Cart-v0"), "tiles:4",
     "features tiles:4: 1 dimensions of tiles, the world has 2 (the tracking error and the velocity)"),
    (lambda: gym.make("testbed/Maze-v0", layout="grid3x3"), "tiles:4x4",
     "features tiles:4x4: 2 dimensions of tiles, the world has 3 (x, y and yaw)"),
])
def test_tiles_for_refuses_features_that_do_not_fit(make, spec, message):
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        tiles_for(make(), spec, 8)


def test_tiles_for_an_env_made_by_hand():
    env = tiles_for(Plain(_box([0, 0], [1, 1])), "tiles:4x4", 1)
    assert env.observation([0.3, 0.8]).tolist() == [1 * 5 + 3]


def test_tiles_for_the_cart_codes_its_tracking_error_and_velocity_with_five_forces():
    # the cart's observation (x, v, target, ·) → (x − target, v) over ±1 and ±3; 4 x 4 tiles, one tiling
    # (5 x 5): x = 0.5, target −0.4 is an error of 0.9, tile floor(1.9 · 2) = 3; v = 1.2 is tile
    # floor(4.2 · 4/6) = 2; index 3 · 5 + 2 = 17
    env = tiles_for(gym.make("testbed/Cart-v0"), "tiles:4x4", 1)
    tiled = env.env
    assert tiled.coder.low.tolist() == [-1.0, -3.0] and tiled.coder.high.tolist() == [1.0, 3.0]
    assert tiled.observation(tiled.env.observation(np.array([0.5, 1.2, -0.4, 0.7]))).tolist() == [17]
    assert env.action_space == gym.spaces.Discrete(5) and env.observation_space == gym.spaces.MultiDiscrete([25])
    obs, _ = env.reset(seed=0)
    env.step(4)  # the largest of five force levels: +8 N
    assert env.unwrapped.data.ctrl[0] == pytest.approx(8.0) and 0 <= obs[0] < 25
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # 8 tilings are enough for 2 dimensions, and the bounds are float64
        hashed = tiles_for(gym.make("testbed/Cart-v0"), "tiles:4x4", 8, hash_size=50)
    assert hashed.env.coder.n_tilings == 8 and hashed.env.coder.hash_size == 50
    assert hashed.observation_space == gym.spaces.MultiDiscrete([50] * 8)


def test_tiles_for_the_maze_codes_x_y_and_a_wrapping_yaw():
    # grid3x3 with cells of 0.5: x and y over [0, 1.5], yaw over [−π, π) wrapping; tiles 3 x 3 x 4, one
    # tiling: 4 x 4 x 4 tiles (no extra yaw tile), strides (16, 4, 1). x = 1.2 is tile floor(2.4) = 2,
    # y = 1.1 tile floor(2.2) = 2, yaw −3 tile floor(0.14/2π · 4) = 0: index 40 (velocity 0.9 and the
    # first range 2.0 are not read). The start, (0.25, 1.25) facing east: tiles 0, 2, 2, index 10
    from sim.layouts import load_layout
    env = tiles_for(gym.make("testbed/Maze-v0", layout=load_layout("grid3x3", cell_size=0.5)), "tiles:3x3x4", 1)
    assert env.dims == [0, 1, 4] and env.coder.wrap.tolist() == [False, False, True]
    assert env.coder.low.tolist() == [0.0, 0.0, -math.pi] and env.coder.high.tolist() == [1.5, 1.5, math.pi]
    o = np.zeros(13)
    o[[0, 1, 2, 4, 5]] = 1.2, 1.1, 0.9, -3.0, 2.0
    assert env.observation(o).tolist() == [40]
    assert env.reset(seed=0)[0].tolist() == [10]
    hashed = tiles_for(gym.make("testbed/Maze-v0", layout="grid3x3"), "tiles:3x3x4", 16, hash_size=100)
    assert hashed.coder.n_tilings == 16 and hashed.coder.hash_size == 100
