"""The tabular agents by hand: one update of each worked out (a mask on the max, γ < 1, a step-size
exponent ω that is not 1, Double Q's coin and tie-break from given uniforms, a truncated Monte
Carlo episode bootstrapped), the agent's randomness as its seed's stream, the hyperparameters
refused at their boundaries, and the agent file: what it records, the older format it still
reads, and each way a file or a world can be wrong. (Learning whole tasks is tested in
test_learning.py.)"""

import json
import math
from importlib.metadata import version

import gymnasium as gym
import numpy as np
import pytest
from fakes import resave as _resave

from learning import (AGENTS, SARSA, DoubleQLearning, EpsilonGreedy, ExpectedSARSA, Greedy, Linear,
                      MonteCarloControl, QLearning, Softmax, check_agent_fits, load_agent, make_agent)
from learning import agents as agents_module
from learning.agents import FORMAT, READS, world_fingerprint


def given_uniforms(agent, *u):
    """Make the agent's next uniforms (exploration, coin flips, tie-breaks) the given numbers."""
    agent._u, agent._k = np.array(u, dtype=float), 0


# -- construction ------------------------------------------------------------------------------
def test_defaults_and_hyperparameters():
    a = QLearning(3, 2, seed=4)
    assert (a.alpha, a.gamma, a.omega, a.q_init, a.episodes) == (0.1, 0.99, None, 0.0, 0)
    assert isinstance(a.policy, EpsilonGreedy) and a.policy.epsilon == 0.1
    assert a.hyperparameters() == {"alpha": 0.1, "gamma": 0.99, "omega": None, "q_init": 0.0, "seed": 4,
                                   "policy": {"type": "EpsilonGreedy", "epsilon": {"type": "Constant", "value": 0.1}}}
    b = SARSA(2, 3, alpha=1, gamma=0, q_init=2.5, omega=0.5, policy=Greedy(), seed=None)
    assert b.q.tolist() == [[2.5] * 3] * 2 and b.visits.tolist() == [[0] * 3] * 2 and b.visits.dtype == np.int64
    assert b.hyperparameters()["policy"] == {"type": "Greedy"} and b.hyperparameters()["omega"] == 0.5
    assert MonteCarloControl(2, 2).hyperparameters()["first_visit"] is True
    assert MonteCarloControl(2, 2, first_visit=0).first_visit is False


def test_the_smallest_and_the_widest_settings_are_accepted():
    a = QLearning(1, 1, alpha=1.0, gamma=1.0, omega=1.0)
    assert a.q.shape == (1, 1)
    QLearning(np.int64(2), np.int64(2), gamma=0.0, omega=1e-9)  # numpy integers are integers


@pytest.mark.parametrize("kwargs,message", [
    ({"n_states": 0}, "^n_states must be an integer >= 1, got 0$"),
    ({"n_states": 2.0}, "^n_states must be an integer >= 1, got 2.0$"),  # a float is not a count
    ({"n_actions": 0}, "^n_actions must be an integer >= 1, got 0$"),
    ({"alpha": 0.0}, r"^alpha must be in \(0, 1\], got 0.0$"),
    ({"alpha": "0.5"}, r"^alpha must be in \(0, 1\], got '0.5'$"),
    ({"gamma": -0.1}, r"^gamma must be in \[0, 1\], got -0.1$"),
    ({"gamma": 1.01}, r"^gamma must be in \[0, 1\], got 1.01$"),
    ({"gamma": "1"}, r"^gamma must be in \[0, 1\], got '1'$"),
    ({"omega": 0.0}, r"^omega must be in \(0, 1\] \(alpha = 1/n\^omega\), got 0.0$"),
    ({"omega": 1.5}, r"^omega must be in \(0, 1\]"),
    ({"q_init": math.inf}, "^q_init must be finite, got inf$"),
    ({"q_init": math.nan}, "^q_init must be finite, got nan$"),
])
def test_bad_hyperparameters_are_refused_with_their_range(kwargs, message):
    args = {"n_states": 3, "n_actions": 2, **kwargs}
    with pytest.raises(ValueError, match=message):
        QLearning(args.pop("n_states"), args.pop("n_actions"), **args)


def test_make_agent_by_name():
    assert type(make_agent("expected-sarsa", 3, 2, alpha=0.5)) is ExpectedSARSA
    assert make_agent("monte-carlo", 3, 2, first_visit=False).first_visit is False
    with pytest.raises(ValueError, match=r"^algorithm must be one of \[.*'q-learning'.*\], got 'ppo'$"):
        make_agent("ppo", 3, 2)
    assert {"q-learning", "sarsa", "expected-sarsa", "double-q-learning", "monte-carlo"} <= set(AGENTS)


# -- randomness --------------------------------------------------------------------------------
def test_the_agents_uniforms_are_its_seeds_stream_across_blocks():
    a = QLearning(2, 2, seed=11)
    drawn = [a._uniform() for _ in range(agents_module._BLOCK + 5)]  # past the first block
    np.testing.assert_array_equal(drawn, np.random.default_rng(11).random(len(drawn)))
    assert all(type(u) is float for u in drawn[:3])
    gen = np.random.default_rng(5)
    b = QLearning(2, 2, seed=gen)
    assert b.rng is gen and b.seed is None  # a Generator is used as it is, and cannot be saved as a seed


def test_act_and_greedy_draw_from_the_agents_uniforms():
    a = QLearning(2, 4, policy=EpsilonGreedy(0.5), seed=0)
    a.q[1] = [0.0, 3.0, 3.0, 1.0]
    given_uniforms(a, 0.3, 0.9, 0.6, 0.2, 0.7)
    # 0.3 < ε explores: int(0.3/0.5 · 4) = 2; 0.9 exploits, (0.9 − 0.5)/0.5 = 0.8 breaks the tie of 1, 2 -> 2
    assert [a.act(1), a.act(1)] == [2, 2]
    assert a.act(1, mask=[1, 0, 0, 1]) == 3  # 0.6 exploits among 0 and 3
    assert [a.greedy(1), a.greedy(1)] == [1, 2]  # the tie broken by 0.2, then by 0.7
    given_uniforms(a, 0.0)
    assert a.greedy(1, mask=[1, 0, 0, 1]) == 3  # the best allowed
    assert a.values(1) is a.q[1] or np.array_equal(a.values(1), a.q[1])


def test_episodes_drive_the_schedule():
    a = QLearning(2, 2, policy=EpsilonGreedy(Linear(0.9, 0.1, 4)), seed=0)
    a.begin_episode()
    assert a.policy.epsilon == 0.9
    a.end_episode()
    a.end_episode()
    a.begin_episode()  # episode 2 of 4: halfway
    assert a.episodes == 2 and a.policy.epsilon == pytest.approx(0.5)


# -- one update by hand ------------------------------------------------------------------------
def test_q_learning_update_by_hand_with_a_mask():
    a = QLearning(3, 3, alpha=0.5, gamma=0.9, seed=0)
    a.q[2] = [1.0, 5.0, 3.0]
    a.q[0, 1] = 2.0
    a.update(0, 1, 1.0, 2, 0, False, False, mask=[1, 0, 1])  # max over the allowed: 3, not 5
    assert a.q[0, 1] == pytest.approx(2.0 + 0.5 * (1.0 + 0.9 * 3.0 - 2.0))
    a.update(1, 0, 1.0, 2, 0, False, False)  # unmasked: 5
    assert a.q[1, 0] == pytest.approx(0.5 * (1.0 + 4.5))
    a.update(1, 2, 2.0, 2, 0, True, False)  # terminal: the future is worth nothing
    assert a.q[1, 2] == pytest.approx(1.0)


def test_step_size_decays_as_one_over_n_to_the_omega():
    a = QLearning(2, 2, gamma=0.5, omega=0.5, seed=0)
    assert [a.step_size(0, 1) for _ in range(3)] == pytest.approx([1.0, 1 / math.sqrt(2), 1 / math.sqrt(3)])
    assert a.visits.tolist() == [[0, 3], [0, 0]]
    b = QLearning(2, 2, alpha=0.3, seed=0)
    assert b.step_size(0, 0) == 0.3 and b.visits.sum() == 0  # constant α counts no visits
    # two updates toward 4 with α = 1, then 1/√2: 4, then 4 + (0 − 4)/√2
    c = QLearning(1, 1, gamma=0.0, omega=0.5, seed=0)
    c.update(0, 0, 4.0, 0, 0, True, False)
    c.update(0, 0, 0.0, 0, 0, True, False)
    assert c.q[0, 0] == pytest.approx(4.0 - 4.0 / math.sqrt(2))


@pytest.mark.parametrize("cls", [QLearning, SARSA, ExpectedSARSA, DoubleQLearning, MonteCarloControl])
def test_every_agent_steps_by_its_own_pairs_visit_count(cls):
    # ω = 0.5: the second update of (1, 0) has α = 1/√2, and no other pair's count moves
    a = cls(3, 2, gamma=0.0, omega=0.5, policy=Greedy(), seed=0)
    for r in (4.0, 0.0):
        a.begin_episode()
        given_uniforms(a, 0.1, 0.1)  # Double Q: A both times
        a.update(1, 0, r, 2, 0, True, False)
    assert a.visits.tolist() == [[0, 0], [2, 0], [0, 0]]
    table = a.qa if cls is DoubleQLearning else a.q
    assert table[1, 0] == pytest.approx(4.0 - 4.0 / math.sqrt(2))


def test_sarsa_uses_the_next_action_taken():
    a = SARSA(3, 3, alpha=0.5, gamma=0.9, seed=0)
    a.q[2] = [1.0, 5.0, 3.0]
    a.update(0, 0, 1.0, 2, 2, False, False)  # Q(s', a') = 3, not the max
    assert a.q[0, 0] == pytest.approx(0.5 * (1.0 + 2.7))
    a.update(1, 0, 1.0, 2, 2, True, False)
    assert a.q[1, 0] == pytest.approx(0.5)


def test_expected_sarsa_averages_under_the_policy_and_its_mask():
    a = ExpectedSARSA(3, 3, alpha=0.5, gamma=0.9, policy=EpsilonGreedy(0.3), seed=0)
    a.q[2] = [1.0, 5.0, 3.0]
    a.q[0, 0] = 2.0
    a.update(0, 0, 1.0, 2, None, False, False)  # π = (0.1, 0.8, 0.1): E Q = 0.1 + 4 + 0.3 = 4.4
    assert a.q[0, 0] == pytest.approx(2.0 + 0.5 * (1.0 + 0.9 * 4.4 - 2.0))
    a.update(1, 0, 1.0, 2, None, False, False, mask=[1, 0, 1])  # π = (0.15, 0, 0.85): E Q = 2.7
    assert a.q[1, 0] == pytest.approx(0.5 * (1.0 + 0.9 * 2.7))
    a.update(1, 1, 2.0, 2, None, True, False)
    assert a.q[1, 1] == pytest.approx(1.0)


def test_double_q_coin_and_tie_break_by_hand():
    a = DoubleQLearning(3, 2, alpha=0.5, gamma=0.9, seed=0)
    a.qa[2] = [4.0, 4.0]  # A ties: its pick of argmax is the tie-break's
    a.qb[2] = [10.0, 2.0]
    given_uniforms(a, 0.3, 0.9)  # 0.3 < 0.5: A is updated; 0.9 picks action 1 of A's tie; B values it at 2
    a.update(0, 0, 1.0, 2, None, False, False)
    assert a.qa[0, 0] == pytest.approx(0.5 * (1.0 + 0.9 * 2.0)) and a.qb[0, 0] == 0.0
    assert a.q[0, 0] == pytest.approx(0.5 * a.qa[0, 0])  # the table acted on is the mean
    a.qb[2] = [4.0, 4.0]
    a.qa[2] = [2.0, 10.0]
    given_uniforms(a, 0.5, 0.1)  # 0.5 is not < 0.5: B is updated; 0.1 picks action 0 of B's tie; A says 2
    a.update(1, 1, 1.0, 2, None, False, False)
    assert a.qb[1, 1] == pytest.approx(0.5 * (1.0 + 0.9 * 2.0)) and a.qa[1, 1] == 0.0
    given_uniforms(a, 0.7)
    a.update(1, 1, 3.0, 2, None, True, False)  # terminal: B again, toward r alone
    assert a.qb[1, 1] == pytest.approx(1.4 + 0.5 * (3.0 - 1.4))
    assert a.q[1, 1] == pytest.approx(0.5 * a.qb[1, 1])


def test_double_q_max_respects_the_mask():
    a = DoubleQLearning(3, 3, alpha=1.0, gamma=1.0, seed=0)
    a.qa[2] = [1.0, 9.0, 2.0]
    a.qb[2] = [5.0, 0.0, 7.0]
    given_uniforms(a, 0.1, 0.5)
    a.update(0, 0, 0.0, 2, None, False, False, mask=[1, 0, 1])  # A's best allowed is 2; B says 7
    assert a.qa[0, 0] == 7.0


def test_monte_carlo_truncated_episode_by_hand():
    a = MonteCarloControl(3, 2, alpha=0.5, gamma=0.5, first_visit=True, seed=0)
    a.q[2] = [8.0, 4.0]
    a.begin_episode()
    a.update(0, 0, 1.0, 1, 1, False, False)
    a.update(1, 1, 2.0, 0, 0, False, False)
    a.update(0, 0, 0.0, 2, 0, False, False)
    assert a.q[0, 0] == a.q[1, 1] == 0.0  # nothing moves before the episode ends
    a.update(0, 1, 4.0, 2, 0, False, True, mask=[0, 1])  # cut off: G_T = max of the allowed, 4
    # returns backwards: t=3: 4 + 2 = 6; t=2: 0 + 3 = 3; t=1: 2 + 1.5 = 3.5; t=0: 1 + 1.75 = 2.75
    assert a.q[0, 1] == pytest.approx(3.0)
    assert a.q[1, 1] == pytest.approx(1.75)
    assert a.q[0, 0] == pytest.approx(1.375)  # first visit only: t = 0's return
    assert a._episode == []
    b = MonteCarloControl(3, 2, alpha=0.5, gamma=0.5, first_visit=False, seed=0)
    b.q[2] = [8.0, 4.0]
    b.begin_episode()
    for step in ((0, 0, 1.0, 1, 1), (1, 1, 2.0, 0, 0), (0, 0, 0.0, 2, 0)):
        b.update(*step, False, False)
    b.update(0, 1, 4.0, 2, 0, True, False)  # terminated: G_T = 0; returns 4, 2, 3, 2.5
    # every visit, latest first: Q(0,0) ← 0 + 0.5·(2 − 0) = 1, then 1 + 0.5·(2.5 − 1) = 1.75
    assert (b.q[0, 1], b.q[1, 1], b.q[0, 0]) == pytest.approx((2.0, 1.5, 1.75))


def test_monte_carlo_learns_without_a_begin_episode_call():
    a = MonteCarloControl(2, 1, alpha=1.0, gamma=1.0, seed=0)  # a fresh agent, driven by hand
    a.update(0, 0, 2.0, 1, None, True, False)
    assert a.q[0, 0] == 2.0


def test_monte_carlo_episodes_start_afresh():
    a = MonteCarloControl(2, 1, alpha=1.0, gamma=1.0, seed=0)
    a.begin_episode()
    a.update(0, 0, 5.0, 1, 0, False, False)  # an episode abandoned before its end
    a.begin_episode()
    a.update(1, 0, 1.0, 0, None, True, False)
    assert a.q.tolist() == [[0.0], [1.0]]  # the abandoned step's reward is not in it


# -- saving and loading ------------------------------------------------------------------------
def _meta(path):
    with np.load(path) as f:
        return json.loads(str(f["meta"]))


def test_the_file_records_format_world_discretizer_and_version(tmp_path):
    from sim.discretize import MazeCells
    env = MazeCells(gym.make("testbed/Maze-v0", layout="grid3x3"))
    a = QLearning(8, 5, seed=2)
    path = a.save(tmp_path / "deep" / "er" / "agent.npz", env=env)  # folders are made
    a.save(tmp_path / "deep" / "er" / "agent.npz", env=env)  # and may exist already
    meta = _meta(path)
    assert meta["format"] == FORMAT == "testbed-agent/2" and FORMAT in READS and "testbed-agent/1" in READS
    assert meta["algorithm"] == "q-learning" and (meta["n_states"], meta["n_actions"]) == (8, 5)
    assert meta["world"] == world_fingerprint(env) and meta["discretizer"] == env.discretizer_spec
    assert meta["package_version"] == version("testbed") and meta["episodes"] == 0 and meta["extra"] == {}
    back = load_agent(path, env)
    assert back.discretizer == {"type": "maze_cells", "headings": 1} and back.env_kwargs == {"layout": "grid3x3"}
    assert sorted(p.name for p in path.parent.iterdir()) == ["agent.npz"]  # no temporary file left behind
    named = a.save(tmp_path / "named.npz", env_id="FrozenLake-v1", env_kwargs={"is_slippery": False},
                   discretizer={"type": "given"})
    meta = _meta(named)
    assert meta["world"] == {"env_id": "FrozenLake-v1", "env_kwargs": {"is_slippery": False}}
    assert meta["discretizer"] == {"type": "given"}
    assert _meta(a.save(tmp_path / "bare.npz"))["world"] == {"env_id": None, "env_kwargs": {}}
    # keyword arguments that are not JSON (a path) are written as their text
    assert _meta(a.save(tmp_path / "p.npz", env_id="X", env_kwargs={"layout": tmp_path / "m.txt"}))["world"] == \
        {"env_id": "X", "env_kwargs": {"layout": str(tmp_path / "m.txt")}}


def test_save_without_an_installed_package_says_unknown(tmp_path, monkeypatch):
    def missing(name):
        raise agents_module.PackageNotFoundError(name)
    monkeypatch.setattr(agents_module, "version", missing)
    assert _meta(QLearning(2, 2).save(tmp_path / "a.npz"))["package_version"] == "unknown"


def test_a_numpy_integer_seed_saves_and_loads(tmp_path):
    # seeds from np.arange or rng.integers: saved as a number, so the file loads
    a = QLearning(4, 2, seed=np.int64(3))
    back = load_agent(a.save(tmp_path / "a.npz"))
    assert back.seed == 3 and back.rng.bit_generator.state == a.rng.bit_generator.state


def test_load_restores_every_counter(tmp_path):
    a = DoubleQLearning(3, 2, alpha=0.5, gamma=0.9, omega=0.5, policy=Softmax(0.7), q_init=1.0, seed=8)
    a.qa[1, 1], a.qb[2, 0], a.q[0, 1] = 2.0, -1.0, 0.25
    a.visits[1, 0] = 4
    for _ in range(7):
        a._uniform()
    a.episodes = 12
    b = load_agent(a.save(tmp_path / "d.npz"))
    assert type(b) is DoubleQLearning and b.hyperparameters() == a.hyperparameters()
    for name in ("q", "qa", "qb", "visits", "_u"):
        np.testing.assert_array_equal(getattr(b, name), getattr(a, name))
    assert b.q.dtype == np.float64 and b.visits.dtype == np.int64
    assert (b._k, b.episodes) == (7, 12) and b._uniform() == a._uniform()
    assert b.world == {"env_id": None, "env_kwargs": {}} and b.env_id is None and b.discretizer is None
    mc = load_agent(MonteCarloControl(2, 2, first_visit=False, seed=1).save(tmp_path / "mc.npz"))
    assert type(mc) is MonteCarloControl and mc.first_visit is False


def test_a_format_1_file_still_loads_and_names_its_world(tmp_path):
    path = QLearning(16, 4, seed=0).save(tmp_path / "v2.npz", env=gym.make("FrozenLake-v1"))

    def to_v1(m):
        m.update(format="testbed-agent/1", env_id="FrozenLake-v1", env_kwargs={"map_name": "4x4"})
        del m["world"]
    old = load_agent(_resave(path, tmp_path / "v1.npz", to_v1), gym.make("FrozenLake-v1"))
    assert (old.env_id, old.env_kwargs) == ("FrozenLake-v1", {"map_name": "4x4"})

    def bare_v1(m):
        m.update(format="testbed-agent/1", env_id="FrozenLake-v1")
        del m["world"]
    assert load_agent(_resave(path, tmp_path / "bare1.npz", bare_v1)).env_kwargs == {}  # none named: none
    no_kwargs = load_agent(_resave(path, tmp_path / "w.npz", lambda m: m.update(world={"env_id": "FrozenLake-v1"})))
    assert (no_kwargs.env_id, no_kwargs.env_kwargs) == ("FrozenLake-v1", {})
    with pytest.raises(ValueError, match="^agent: trained on FrozenLake-v1, used with CliffWalking-v1$"):
        check_agent_fits(old, Impostor())


class Impostor:
    """An env of FrozenLake's sizes that says it is CliffWalking: past the size check, to the id check."""

    def __init__(self):
        from gymnasium import spaces
        self.observation_space, self.action_space = spaces.Discrete(16), spaces.Discrete(4)
        self.unwrapped, self.spec = self, gym.spec("CliffWalking-v1")


def test_bad_agent_files_name_the_file_and_the_field(tmp_path):
    path = QLearning(16, 4, seed=0).save(tmp_path / "fl.npz", env=gym.make("FrozenLake-v1"))
    dq = DoubleQLearning(16, 4, seed=0).save(tmp_path / "dq.npz")
    cases = [
        (_resave(path, tmp_path / "a.npz", lambda m: m.update(n_states="16")),
         "a.npz: field 'n_states' is str, expected int"),
        (_resave(path, tmp_path / "a2.npz", lambda m: m.update(n_actions=4.0)),
         "a2.npz: field 'n_actions' is float, expected int"),
        (_resave(path, tmp_path / "a3.npz", lambda m: m.pop("n_actions")), "a3.npz: agent file lacks the field 'n_actions'"),
        (_resave(path, tmp_path / "b.npz", lambda m: m.update(algorithm=3)), "b.npz: field 'algorithm' is int"),
        (_resave(path, tmp_path / "c.npz", lambda m: m.update(hyperparameters=[])),
         "c.npz: field 'hyperparameters' is list, expected dict"),
        (_resave(path, tmp_path / "d.npz", lambda m: m.pop("episodes")), "d.npz: agent file lacks the field 'episodes'"),
        (_resave(path, tmp_path / "e.npz", lambda m: m.pop("rng_state")),
         "e.npz: agent file lacks the field 'rng_state'"),
        (_resave(path, tmp_path / "f.npz", lambda m: m["hyperparameters"].update(alpha=5.0)),
         r"f.npz: field 'hyperparameters' does not make a q-learning agent \(alpha must be in"),
        (_resave(path, tmp_path / "g.npz", lambda m: m["hyperparameters"].pop("policy")),
         "g.npz: field 'hyperparameters' does not make a q-learning agent"),
        (_resave(path, tmp_path / "h.npz", lambda m: m["hyperparameters"].update(beta=1)),
         "h.npz: field 'hyperparameters' does not make a q-learning agent"),
        (_resave(path, tmp_path / "i.npz", drop=("visits",)), "i.npz: agent file lacks the array 'visits'"),
        (_resave(path, tmp_path / "j.npz", drop=("k",)), "j.npz: agent file lacks the array 'k'"),
        (_resave(path, tmp_path / "k.npz", drop=("q",)), r"k.npz: table 'q' has shape missing, metadata says \(16, 4\)"),
        (_resave(dq, tmp_path / "l.npz", drop=("qb",)), "l.npz: table 'qb' has shape missing"),
        (_resave(path, tmp_path / "m.npz", lambda m: m.update(rng_state={"bit_generator": "MT19937"})),
         "m.npz: the saved RNG state or counters cannot be restored"),
        (_resave(path, tmp_path / "n.npz", lambda m: m.update(episodes="many")),
         "n.npz: the saved RNG state or counters cannot be restored"),
        (_resave(path, tmp_path / "o.npz", meta=np.array("{not json")), "o.npz: field 'meta' is not JSON"),
        (_resave(path, tmp_path / "p.npz", meta=np.array("[1, 2]")), "p.npz: format None is not one this version"),
        (_no_meta(path, tmp_path / "r.npz"),
         r"r.npz: not a testbed agent file \(no 'meta' field\)"),
    ]
    q = np.zeros((16, 4))
    q[5, 2], q[7, 0] = -np.inf, np.nan
    cases.append((_resave(path, tmp_path / "s.npz", q=q),
                  r"s.npz: table 'q' holds -inf at state 5, action 2 \(2 entries not finite\)"))
    for file, message in cases:
        with pytest.raises(ValueError, match=message):
            load_agent(file)
    assert "testbed-agent/1, testbed-agent/2" in _message(_resave(path, tmp_path / "t.npz",
                                                                    lambda m: m.update(format="x")))


def test_damaged_archives_and_members_that_are_not_arrays(tmp_path):
    import io
    import zipfile
    path = QLearning(4, 2, seed=0).save(tmp_path / "a.npz")
    data = bytearray(path.read_bytes())
    at = data.find(b"\x93NUMPY", data.find(b"q.npy"))
    data[at + 100] ^= 0xFF  # one flipped byte inside the table: its CRC no longer matches
    (tmp_path / "crc.npz").write_bytes(bytes(data))
    assert _message(tmp_path / "crc.npz") == f"{tmp_path / 'crc.npz'}: not a testbed agent file (a damaged .npz " \
                                                "archive: BadZipFile)"
    with np.load(path) as f, zipfile.ZipFile(tmp_path / "raw.npz", "w") as z:
        for k in f.files:
            if k != "q":
                buf = io.BytesIO()
                np.save(buf, f[k])
                z.writestr(k + ".npy", buf.getvalue())
        z.writestr("q.npy", b"not an array")  # np.load would hand these bytes back as they are
    assert _message(tmp_path / "raw.npz").endswith("raw.npz: not a testbed agent file (member 'q' is not a numpy array)")


def test_tables_written_with_other_dtypes_load_as_floats_and_counts(tmp_path):
    # a file written by another tool, with an integer table and float32 uniforms: the agent still learns fractions
    path = QLearning(4, 2, alpha=0.5, gamma=0.0, seed=0).save(tmp_path / "a.npz")
    odd = _resave(path, tmp_path / "odd.npz", q=np.zeros((4, 2), dtype=np.int32),
                  visits=np.zeros((4, 2), dtype=np.int8), u=np.zeros(3, dtype=np.float32))
    a = load_agent(odd)
    assert (a.q.dtype, a.visits.dtype, a._u.dtype) == (np.float64, np.int64, np.float64)
    a.update(0, 0, 1.0, 1, 0, True, False)
    assert a.q[0, 0] == 0.5
    big = load_agent(_resave(path, tmp_path / "big.npz", visits=np.full((4, 2), 127, dtype=np.int8)))
    big.omega = 1.0
    assert big.step_size(0, 0) == 1 / 128  # an int8 count would wrap round to -128


def test_omega_and_seed_of_numpy_types_round_trip(tmp_path):
    a = SARSA(3, 2, omega=np.float32(0.5), seed=np.int32(7))
    assert type(a.omega) is float and type(a.seed) is int
    b = load_agent(a.save(tmp_path / "a.npz"))
    assert (b.omega, b.seed) == (0.5, 7)


def _no_meta(path, out):
    with np.load(path) as f:
        data = {k: f[k] for k in f.files if k != "meta"}
    np.savez(out, **data)
    return out


def _message(file):
    with pytest.raises(ValueError) as info:
        load_agent(file)
    return str(info.value)


# -- worlds ------------------------------------------------------------------------------------
def test_world_fingerprint():
    fl = gym.make("FrozenLake-v1", render_mode="ansi", is_slippery=False)
    # the render mode is not part of the world; the keyword arguments are
    assert world_fingerprint(fl) == {"env_id": "FrozenLake-v1", "env_kwargs": {"map_name": "4x4", "is_slippery": False},
                                     "measured": True}
    from gymnasium.envs.toy_text.frozen_lake import FrozenLakeEnv
    assert world_fingerprint(FrozenLakeEnv()) == {"env_id": "FrozenLakeEnv", "env_kwargs": {}, "measured": True}
    import hashlib
    maze = gym.make("testbed/Maze-v0", layout="grid3x3")
    fp = world_fingerprint(maze)
    assert fp["layout_sha256"] == hashlib.sha256("S..\n.#.\n..G".encode()).hexdigest()
    assert fp["env_kwargs"] == {"layout": "grid3x3"}
    import dataclasses
    from pathlib import Path
    odd = Impostor()
    odd.spec = dataclasses.replace(gym.spec("FrozenLake-v1"), kwargs={"map": Path("maps/a.txt"), "render_mode": "human"})
    assert world_fingerprint(odd)["env_kwargs"] == {"map": str(Path("maps/a.txt"))}  # as text, as saved


def test_check_agent_fits(tmp_path):
    fl = gym.make("FrozenLake-v1")
    a = QLearning(16, 4, seed=0)
    check_agent_fits(a, fl)  # a fresh agent knows no world: the sizes are all there is
    boxed = Impostor()
    boxed.observation_space = gym.spaces.Box(0.0, 1.0, (2,))
    with pytest.raises(ValueError, match="^agent: Q-table is 16 states x 4 actions, the environment has None x 4$"):
        check_agent_fits(a, boxed)  # a space with no size is a mismatch, not an AttributeError
    boxed.observation_space, boxed.action_space = fl.observation_space, gym.spaces.Box(0.0, 1.0, (2,))
    with pytest.raises(ValueError, match="the environment has 16 x None$"):
        check_agent_fits(a, boxed)
    path = a.save(tmp_path / "fl.npz", env=fl)
    with pytest.raises(ValueError, match=f"^{path}: Q-table is 16 states x 4 actions"):
        load_agent(path, gym.make("CliffWalking-v1"))  # the message names the file
    with pytest.raises(ValueError, match="^mine: Q-table is 16 states x 4 actions, the environment has 48 x 4$"):
        check_agent_fits(a, gym.make("CliffWalking-v1"), source="mine")
    named = load_agent(a.save(tmp_path / "n.npz", env_id="FrozenLake-v1", env_kwargs={"is_slippery": True}))
    check_agent_fits(named, gym.make("FrozenLake-v1", is_slippery=False))  # only named: the id is checked
    with pytest.raises(ValueError, match="^agent: trained on FrozenLake-v1, used with CliffWalking-v1$"):
        check_agent_fits(named, Impostor())
    measured = load_agent(a.save(tmp_path / "m.npz", env=fl))
    check_agent_fits(measured, gym.make("FrozenLake-v1"))
    with pytest.raises(ValueError, match=r"trained on FrozenLake-v1 with \{'map_name': '4x4'\}, used with "
                                         r"\{'map_name': '4x4', 'is_slippery': False\}"):
        check_agent_fits(measured, gym.make("FrozenLake-v1", is_slippery=False))


def test_a_maze_agent_on_another_layout_names_both(tmp_path):
    from sim.discretize import MazeCells
    env = MazeCells(gym.make("testbed/Maze-v0", layout="random:3x3:1"))
    agent = load_agent(QLearning(env.observation_space.n, 5).save(tmp_path / "a.npz", env=env))
    other = MazeCells(gym.make("testbed/Maze-v0", layout="random:3x3:2"))
    sha = world_fingerprint(env)["layout_sha256"][:12]
    sha2 = world_fingerprint(other)["layout_sha256"][:12]
    with pytest.raises(ValueError, match=rf"^agent: trained on another layout \('random:3x3:1', sha256 {sha}…\) "
                                         rf"than this env's \('random:3x3:2', sha256 {sha2}…\)$"):
        check_agent_fits(agent, other)
