"""Behaviours a plausible bug could break without any other test failing."""

import copy
import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import sim  # noqa: F401
from estimation import ParticleFilter
from estimation.hmm import baum_welch, forward, forward_backward
from learning import (DoubleQLearning, EpsilonGreedy, ExpectedSARSA, Greedy, MonteCarloControl, QLearning,
                      train)


class Corridor(gym.Env):
    """States 0..4; action 1 moves right, 0 stays; reaching 4 terminates with reward 1."""

    observation_space = spaces.Discrete(5)
    action_space = spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.s = 0
        return 0, {}

    def step(self, a):
        self.s = min(self.s + int(a), 4)
        return self.s, float(self.s == 4), self.s == 4, False, {}


class Spy(QLearning):
    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.calls = []

    def update(self, s, a, r, s2, a2, terminated, truncated, mask=None):
        self.calls.append((s, a, s2, terminated, truncated))
        super().update(s, a, r, s2, a2, terminated, truncated, mask)


def test_train_passes_terminated_and_truncated_through_unchanged():
    env = gym.wrappers.TimeLimit(Corridor(), max_episode_steps=3)
    agent = Spy(5, 2, policy=Greedy(), q_init=0.0, seed=0)
    agent.q[:, 1] = 1.0  # always move right: 0→1→2→3, cut by the time limit before reaching 4
    train(env, agent, 1, seed=0)
    assert [c[3:] for c in agent.calls] == [(False, False), (False, False), (False, True)]
    env = gym.wrappers.TimeLimit(Corridor(), max_episode_steps=10)
    agent = Spy(5, 2, policy=Greedy(), seed=0)
    agent.q[:, 1] = 1.0
    train(env, agent, 1, seed=0)
    assert agent.calls[-1] == (3, 1, 4, True, False)  # the goal terminates, not truncates
    agent = Spy(5, 2, policy=Greedy(), seed=0)  # train's own max_steps cuts off as truncation
    agent.q[:, 1] = 1.0
    train(gym.wrappers.TimeLimit(Corridor(), 10), agent, 1, seed=0, max_steps=2)
    assert [c[3:] for c in agent.calls] == [(False, False), (False, True)]


def test_a_time_limit_cut_bootstraps_and_a_terminal_does_not():
    for terminated, expected in ((True, 0.5 * 1.0), (False, 0.5 * (1.0 + 0.9 * 10.0))):
        agent = QLearning(3, 2, alpha=0.5, gamma=0.9, seed=0)
        agent.q[2] = [10.0, 4.0]
        agent.update(0, 1, 1.0, 2, None, terminated, not terminated)
        assert agent.q[0, 1] == pytest.approx(expected)


def test_monte_carlo_bootstraps_a_truncated_tail():
    agent = MonteCarloControl(3, 2, alpha=1.0, gamma=0.5, seed=0)
    agent.q[2] = [8.0, 2.0]
    agent.begin_episode()
    agent.update(0, 1, 1.0, 1, 0, False, False)
    agent.update(1, 0, 2.0, 2, None, False, True)  # cut off at state 2: G = 2 + 0.5 · max Q(2) = 6
    assert agent.q[1, 0] == pytest.approx(2.0 + 0.5 * 8.0)
    assert agent.q[0, 1] == pytest.approx(1.0 + 0.5 * (2.0 + 0.5 * 8.0))
    agent = MonteCarloControl(3, 2, alpha=1.0, gamma=0.5, seed=0)
    agent.q[2] = [8.0, 2.0]
    agent.begin_episode()
    agent.update(1, 0, 2.0, 2, None, True, False)  # terminal: nothing after it
    assert agent.q[1, 0] == pytest.approx(2.0)


@pytest.mark.parametrize("cls", [QLearning, ExpectedSARSA])
def test_targets_respect_the_action_mask_at_the_next_state(cls):
    mask = np.array([1, 0, 1], dtype=np.int8)
    agent = cls(2, 3, alpha=1.0, gamma=1.0, policy=EpsilonGreedy(0.0), seed=0)
    agent.q[1] = [1.0, 100.0, 3.0]  # the best value is on a masked action
    agent.update(0, 0, 0.0, 1, 2, False, False, mask)
    assert agent.q[0, 0] == pytest.approx(3.0)  # max over the allowed ones, and the greedy policy's value


def test_double_q_target_reads_the_other_table():
    agent = DoubleQLearning(2, 2, alpha=1.0, gamma=1.0, seed=0)
    agent.qa[1] = [5.0, 1.0]  # A picks action 0 ...
    agent.qb[1] = [2.0, 9.0]  # ... and B values it at 2 (not 9: B's own max; not 5: A's value)
    qa, qb = agent.qa.copy(), agent.qb.copy()
    u = copy.deepcopy(agent)._uniform()  # the coin that decides which table learns
    agent.update(0, 0, 0.0, 1, None, False, False)
    if u < 0.5:  # A learns from B's value of A's argmax
        assert agent.qa[0, 0] == pytest.approx(2.0) and np.array_equal(agent.qb, qb)
    else:  # B learns from A's value of B's argmax (action 1): 1
        assert agent.qb[0, 0] == pytest.approx(1.0) and np.array_equal(agent.qa, qa)
    assert agent.q[0, 0] == pytest.approx(0.5 * (agent.qa[0, 0] + agent.qb[0, 0]))


def test_both_double_q_branches_read_the_other_table():
    seen = set()
    for seed in range(40):
        agent = DoubleQLearning(2, 2, alpha=1.0, gamma=1.0, seed=seed)
        agent.qa[1] = [5.0, 1.0]
        agent.qb[1] = [2.0, 9.0]
        agent.update(0, 0, 0.0, 1, None, False, False)
        seen.add((agent.qa[0, 0], agent.qb[0, 0]))
    assert seen == {(2.0, 0.0), (0.0, 1.0)}


def test_epsilon_greedy_breaks_ties_uniformly_whatever_the_explore_draw():
    eps = 0.3
    agent = QLearning(1, 3, policy=EpsilonGreedy(eps), seed=0)
    agent.q[0] = [1.0, 0.0, 1.0]  # actions 0 and 2 tie
    n = 60_000
    counts = np.bincount([agent.act(0) for _ in range(n)], minlength=3) / n
    expected = [(1 - eps) / 2 + eps / 3, eps / 3, (1 - eps) / 2 + eps / 3]
    assert np.allclose(counts, expected, atol=4 * math.sqrt(0.25 / n))
    greedy = QLearning(1, 3, policy=Greedy(), seed=1)
    greedy.q[0] = [1.0, 0.0, 1.0]
    c = np.bincount([greedy.act(0) for _ in range(n)], minlength=3) / n
    assert c[1] == 0 and abs(c[0] - 0.5) < 4 * math.sqrt(0.25 / n)


def _log_forward(pi, A, B, obs):
    """Log-space reference: log alpha_t(j) = log B[j, o_t] + logsumexp_i(log alpha_{t-1}(i) + log A[i, j])."""
    from scipy.special import logsumexp
    la = np.log(pi) + np.log(B[:, obs[0]])
    rows = [la]
    for o in obs[1:]:
        la = logsumexp(la[:, None] + np.log(A), axis=0) + np.log(B[:, o])
        rows.append(la)
    L = np.array(rows)
    return L, float(logsumexp(L[-1]))


def test_forward_and_backward_survive_tiny_probabilities_at_every_step():
    rng = np.random.default_rng(3)
    K, M, T = 4, 50, 400
    A = rng.dirichlet(np.ones(K), size=K)
    B = rng.uniform(1.0, 10.0, size=(K, M)) * 1e-30  # every symbol but 0 has probability ~1e-30 ...
    B[:, 0] = 1.0 - B[:, 1:].sum(axis=1)
    obs = rng.integers(1, M, size=T)  # ... and only those are observed: P(obs) ~ 1e-12,000
    pi = np.full(K, 1 / K)
    L, ref = _log_forward(pi, A, B, obs)
    alpha, ll = forward(pi, A, B, obs)
    assert ll == pytest.approx(ref, rel=1e-10) and ll < -10_000  # far below float64's range as a probability
    assert np.allclose(alpha, np.exp(L - L.max(axis=1, keepdims=True)) /
                       np.exp(L - L.max(axis=1, keepdims=True)).sum(axis=1, keepdims=True), atol=1e-9)
    gamma, ll2 = forward_backward(pi, A, B, obs)
    assert ll2 == pytest.approx(ref, rel=1e-10)
    assert np.allclose(gamma.sum(axis=1), 1.0) and np.allclose(gamma[-1], alpha[-1])


def test_baum_welch_learns_the_initial_distribution():
    # every sequence starts in state 0, which alone emits symbol 0: pi must go to [1, 0]
    A = np.array([[0.5, 0.5], [0.5, 0.5]])
    B = np.array([[0.9, 0.1], [0.0, 1.0]])
    rng = np.random.default_rng(0)
    seqs = [[0] + list(rng.integers(0, 2, size=9)) for _ in range(30)]
    fit = baum_welch(seqs, 2, 2, init=(np.array([0.5, 0.5]), A, B), n_iter=1)
    gammas = [forward_backward(np.array([0.5, 0.5]), A, B, s)[0][0] for s in seqs]
    assert np.allclose(fit.pi, np.mean(gammas, axis=0)) and fit.pi[0] == pytest.approx(1.0)


def test_roughening_jitter_has_the_stated_size():
    N, K, d = 20_000, 0.2, 2
    rng = np.random.default_rng(0)
    particles = rng.uniform([0, 0], [4, 1], size=(N, d))  # ranges 4 and 1
    pf = ParticleFilter(particles.copy(), lambda p, u, r: p, lambda p, z: np.zeros(len(p)), roughening=K,
                        ess_threshold=1.0, seed=1)
    before = pf.particles.copy()
    pf.resample_fn = lambda W, rng: np.arange(len(W))  # keep every particle in place: only the jitter moves them
    pf.resample()
    jitter = pf.particles - before
    expected = K * np.ptp(before, axis=0) * N ** (-1 / d)
    assert np.allclose(jitter.std(axis=0), expected, rtol=0.03) and np.allclose(jitter.mean(axis=0), 0, atol=3e-3)


def test_maze_model_veers_the_way_the_physics_does():
    from sim.layouts import EAST, NORTH, SOUTH, WEST, left_of, right_of
    from sim.maze_model import tabular_model
    assert (left_of(NORTH), right_of(NORTH), left_of(EAST), right_of(EAST)) == (WEST, EAST, NORTH, SOUTH)
    layout = "#####\n#S..#\n#...#\n#..G#\n#####\n"
    lay = sim.load_layout(layout)
    P = tabular_model(lay, slip=1.0)
    centre = lay.cell_index((2, 2))
    seen = {NORTH: set(), EAST: set(), SOUTH: set(), WEST: set()}
    for seed in range(24):
        env = gym.make("testbed/Maze-v0", layout=layout, slip=1.0).unwrapped
        env.reset(seed=seed, options={"start": [2, 2]})
        for a in (NORTH, EAST, SOUTH, WEST):
            env.reset(options={"start": [2, 2]})
            u = copy.deepcopy(env.np_random).random()  # the draw the step will make
            _, _, _, _, info = env.step(a)
            veer = left_of(a) if u < 0.5 else right_of(a)
            assert info["cell"] == lay.step((2, 2), veer)  # the physics veers to the side the draw says
            seen[a].add(lay.cell_index(info["cell"]))
    for a in seen:  # and reaches exactly the model's outcomes, each with probability 1/2
        outcomes = {s2: p for p, s2, _, _ in P[centre][a]}
        assert seen[a] == set(outcomes) and all(p == pytest.approx(0.5) for p in outcomes.values())


def test_time_limit_truncates_at_the_limit_not_before():
    env = gym.make("testbed/LostTraveller-v0", max_episode_steps=7)
    env.reset(seed=0, options={"start": "A"})
    for k in range(1, 8):
        _, _, terminated, truncated, _ = env.step(0)  # stay at A: never terminal
        assert not terminated and truncated == (k == 7)
    maze = gym.make("testbed/Maze-v0", layout="grid3x3")
    assert maze.spec.max_episode_steps == 200
    maze.reset(seed=0)
    for k in range(1, 201):
        _, _, terminated, truncated, _ = maze.step(0)
        assert truncated == (k == 200) and not terminated


def test_vector_envs_give_the_values_single_envs_give():
    make = lambda: gym.make("testbed/Maze-v0", layout="grid3x3", slip=0.3)  # noqa: E731
    venv = gym.vector.SyncVectorEnv([make, make])
    obs, _ = venv.reset(seed=[4, 9])
    singles = [make(), make()]
    sobs = [e.reset(seed=s)[0] for e, s in zip(singles, (4, 9))]
    assert np.array_equal(obs, np.stack(sobs))
    rng = np.random.default_rng(0)
    for _ in range(12):
        actions = rng.integers(5, size=2)
        o, r, te, tr, _ = venv.step(actions)
        for i, e in enumerate(singles):
            so, sr, ste, _, _ = e.step(int(actions[i]))
            assert np.array_equal(o[i], so) and r[i] == sr and te[i] == ste
            if ste:
                break
        if te.any():
            break
    venv.close()
