"""Tile coding and the linear agents: active features, sharing by closeness, hashing, wrapping, the
one-tiling equivalence with tabular SARSA, true online SARSA(λ) against its forward view."""

import math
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
