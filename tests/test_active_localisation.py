"""The active walk's pieces: the servo's turn table, the telling path past look-alike places,
the risk that a slip fools MCL, and the chooser that puts them together."""

import math

import gymnasium as gym
import numpy as np
import pytest

import sim  # noqa: F401
from estimation.maze.mcl import SITUATIONS, TURN_EDGES, MotionModel, measure_turns, sample_motion
from estimation.maze.active import SlipRisk
from estimation.maze.problem import MazeSetup
from estimation.maze.range_models import WallMap
from learning.pomdp import POMDP, hypotheses, telling_path
from sim.layouts import EAST, NORTH, WEST, left_of, right_of

EXACT = MotionModel.exact()


@pytest.fixture(scope="module")
def walls():
    return WallMap("labyrinth")


def _yaw_after(walls, pose, action, model=EXACT):
    return float(sample_motion(np.array([pose]), action, np.random.default_rng(0), walls=walls, slip=0.0,
                               model=model)[0, 2])


def test_the_turn_table_is_indexed_by_where_the_move_starts_and_how_far_it_turns(walls):
    y = walls.layout.rows - 1 - 5 + 0.5  # (5, 5): east of it free, north and west of it walls
    share = np.asarray(EXACT.turn_share)
    # free (east), from the centre, a quarter turn (bin 2): row 0
    assert _yaw_after(walls, [5.5, y, math.pi / 2], EAST) == pytest.approx(math.pi / 2 - share[0, 2] * math.pi / 2)
    # free, 0.15 m off the centre (beyond `centred` = 0.1): row 1
    assert _yaw_after(walls, [5.35, y, math.pi / 2], EAST) == pytest.approx(math.pi / 2 - share[1, 2] * math.pi / 2)
    # 0.09 m off: still from the centre
    assert _yaw_after(walls, [5.41, y, math.pi / 2], EAST) == pytest.approx(math.pi / 2 - share[0, 2] * math.pi / 2)
    # blocked (north), from the centre and off it, a quarter turn: rows 2 and 3
    assert _yaw_after(walls, [5.5, y, 0.0], NORTH) == pytest.approx(share[2, 2] * math.pi / 2)
    assert _yaw_after(walls, [5.35, y, 0.0], NORTH) == pytest.approx(share[3, 2] * math.pi / 2)
    # the bins' edges: a turn of 0.29 lies in bin 0, 0.31 in bin 1 (off the centre, where they differ)
    assert _yaw_after(walls, [5.35, y, -0.29], EAST) == pytest.approx(-0.29 + share[1, 0] * 0.29)
    assert _yaw_after(walls, [5.35, y, -0.31], EAST) == pytest.approx(-0.31 + share[1, 1] * 0.31)
    # a half turn from the centre (bin 4), free and blocked
    assert _yaw_after(walls, [5.5, y, math.pi], EAST) == pytest.approx(math.pi - share[0, 4] * math.pi)
    assert _yaw_after(walls, [5.5, y, 0.0], WEST) == pytest.approx(-share[2, 4] * math.pi)
    assert TURN_EDGES == (0.3, 1.3, 1.8, 2.9) and len(SITUATIONS) == share.shape[0] == 4


def test_the_turn_spread_has_a_floor_and_the_exact_model_none(walls):
    y = walls.layout.rows - 1 - 5 + 0.5
    p = np.tile([5.5, y, math.pi / 2], (20_000, 1))
    flat = MotionModel(turn_sd=tuple((0.0,) * 5 for _ in range(4)), alpha1=0, alpha2=0, alpha3=0, alpha4=0)
    yaw = sample_motion(p, EAST, np.random.default_rng(1), walls=walls, slip=0.0, model=flat)[:, 2]
    assert np.std(yaw) == pytest.approx(flat.turn_sd_min, rel=0.03)  # the floor, 0.02 rad
    wide = MotionModel(turn_sd=tuple((0.3,) * 5 for _ in range(4)), alpha1=0, alpha2=0, alpha3=0, alpha4=0)
    yaw = sample_motion(p, EAST, np.random.default_rng(1), walls=walls, slip=0.0, model=wide)[:, 2]
    assert np.std(yaw) == pytest.approx(0.3, rel=0.03)  # the table's own spread, above the floor
    exact = sample_motion(p[:50], EAST, np.random.default_rng(1), walls=walls, slip=0.0, model=EXACT)
    assert np.ptp(exact, axis=0).tolist() == [0.0, 0.0, 0.0]
    assert np.asarray(EXACT.turn_sd).shape == (4, 5) and not np.asarray(EXACT.turn_sd).any()


def test_the_default_turn_table_is_what_the_servo_does_on_another_maze():
    env = gym.make("testbed/Maze-v0", layout="random:9x9:1", slip=0.2, max_episode_steps=None)
    share, sd, count = measure_turns(env, moves=2500, seed=5)
    assert share.shape == sd.shape == count.shape == (4, 5)
    assert 2400 <= count.sum() <= 2500  # every move but those that end an episode
    seen = (count >= 40) & (np.arange(5) >= 1)  # bin 0's turns are too small for a share
    assert seen.sum() >= 7
    assert np.abs(share - np.asarray(MotionModel().turn_share))[seen].max() < 0.05
    # from the centre into free space the servo makes all of a quarter or a half turn
    assert share[0, 2] == pytest.approx(1.0, abs=0.01) and share[0, 4] == pytest.approx(1.0, abs=0.01)
    assert sd[0, 2] < 0.01 and sd[0, 4] < 0.01
    # a bin never seen takes its nearest seen neighbour's figures (count 0)
    never = np.argwhere(count == 0)
    assert len(never) and all(not np.isnan(share[k, j]) for k, j in never)


def test_hypotheses_are_the_likeliest_states_holding_the_mass():
    b = np.array([0.15, 0.5, 0.05, 0.3])
    assert hypotheses(b, mass=0.8).tolist() == [1, 3]
    assert hypotheses(b, mass=0.81).tolist() == [1, 3, 0]
    assert hypotheses(b, mass=1.0).tolist() == [1, 3, 0, 2]
    assert hypotheses(b, mass=0.5).tolist() == [1]
    assert hypotheses(b, mass=0.99, most=2).tolist() == [1, 3]
    assert hypotheses(np.array([0.5, 0.5]), mass=0.3).tolist() == [0]  # ties: the first
    assert hypotheses(2 * b, mass=0.8).tolist() == [1, 3]  # of the belief's own total
    assert hypotheses(b, mass=0.99, most=1).tolist() == [1]  # one is allowed
    # the defaults: 0.99 of the mass, at most 32 states
    assert hypotheses(np.array([0.5, 0.495, 0.005])).tolist() == [0, 1]
    assert len(hypotheses(np.full(40, 1 / 40))) == 32
    # ties keep the states' order (a stable sort), however many there are
    tied = np.array([0.1, 0.05] * 10) / 1.5
    assert hypotheses(tied, mass=1.0).tolist() == list(range(0, 20, 2)) + list(range(1, 20, 2))
    for bad, msg in (({"mass": 0.0}, "mass must be in \\(0, 1\\], got 0.0"),
                     ({"mass": 1.5}, "mass must be in \\(0, 1\\], got 1.5"),
                     ({"most": 0}, "most must be >= 1, got 0")):
        with pytest.raises(ValueError, match=f"^{msg}$"):
            hypotheses(b, **bad)


def _corridor(reads: str) -> POMDP:
    """A 1 x n corridor, states 0..n-1, actions 0 west and 1 east (a wall stops them), observation
    the letter each cell reads, exactly."""
    n = len(reads)
    letters = sorted(set(reads))
    T = np.zeros((2, n, n))
    for s in range(n):
        T[0, s, max(s - 1, 0)] = 1.0
        T[1, s, min(s + 1, n - 1)] = 1.0
    O = np.zeros((2, n, len(letters)))
    O[:, np.arange(n), [letters.index(ch) for ch in reads]] = 1.0
    return POMDP(T, O, np.zeros((2, n)), 0.9, np.full(n, 1.0 / n))


def test_telling_path_is_the_shortest_way_to_where_look_alikes_differ():
    m = _corridor("ABBBC")
    # states 1 and 2 read B; one step west: 0 reads A, 1 reads B — told apart at once
    assert telling_path(m, [1, 2], [0, 1]) == [0]
    # east alone: 2 and 3 both read B, then 3 and 4 read B and C: two moves
    assert telling_path(m, [1, 2], [1]) == [1, 1]
    assert telling_path(m, [1, 2], [1], depth=1) is None  # not within one move
    assert telling_path(m, [1, 2], [1], depth=0) is None
    # the middle three: west tells 1 (to A) from 2 and 3 (to B)
    assert telling_path(m, [1, 2, 3], [0, 1]) == [0]
    # observations come after an action: 0 and 1 read A and B now, but west takes both to 0 (A, A)
    # and east to 1 and 2 (B, B); east then west takes them to 0 and 1 again, and they differ
    assert telling_path(m, [0, 1], [0, 1]) == [1, 0]
    # the same state twice never differs from itself
    assert telling_path(m, [2, 2], [0, 1], depth=8) is None
    # look-alikes that no path tells apart: a corridor that reads the same everywhere
    assert telling_path(_corridor("BBBB"), [0, 3], [0, 1], depth=8) is None
    # the default depth: 16 moves, no more
    assert telling_path(_corridor("A" + "B" * 17 + "C"), [1, 2], [1]) == [1] * 16
    assert telling_path(_corridor("A" + "B" * 18 + "C"), [1, 2], [1]) is None
    with pytest.raises(ValueError, match="^depth must be >= 0, got -1$"):
        telling_path(m, [1, 2], [0, 1], depth=-1)


def _corridor4(reads: str) -> POMDP:
    """The corridor with two more actions, 2 and 3, that stay where they are."""
    m = _corridor(reads)
    n = len(reads)
    T = np.concatenate([m.T, np.broadcast_to(np.eye(n), (2, n, n))])
    O = np.concatenate([m.O, m.O])
    return POMDP(T, O, np.zeros((4, n)), 0.9, m.start)


def test_telling_path_explores_breadth_first_and_skips_joint_states_it_has_seen():
    # nothing tells a uniform corridor's ends apart: the search ends once every joint state is
    # seen (a handful), not after 4^16 paths
    assert telling_path(_corridor4("BBBBB"), [0, 4], [0, 1, 2, 3]) is None
    m = _corridor("ABBBBBBC")  # from (2, 3), only five moves east or two west tell them apart
    assert telling_path(m, [2, 3], [1, 0]) == [0, 0]
    assert telling_path(m, [2, 3], [1]) == [1] * 4
    # west into the wall leaves (0, 1)... which already differ after the first move: still [0, 0]
    assert telling_path(m, [2, 3], [0]) == [0, 0]


@pytest.fixture(scope="module")
def setup():
    from testbed.localize import LocalizeConfig
    return LocalizeConfig(layout="labyrinth").setup()


def _at(setup, cell, yaw):
    x, y = setup.lay.cell_to_world(cell)
    return np.array([x, y, yaw])


def test_slip_risk_is_the_chance_a_veer_reads_like_another_cell(setup):
    from estimation.maze.active import SlipRisk
    risk = SlipRisk(setup, n=1000, m=1000)
    # (7, 7) facing west, commanded south: veering east bumps the wall, turned half the way from
    # west either side (the servo's turn through ±π), and half of those read like the veer west
    south = [risk(_at(setup, (7, 7), math.pi), 3, np.random.default_rng(s)) for s in (0, 1)]
    assert all(0.03 < r < 0.08 for r in south)
    # commanded north, into the wall: staying and veering west read apart, always
    assert [risk(_at(setup, (7, 7), math.pi), 1, np.random.default_rng(s)) for s in (0, 1)] == [0.0, 0.0]
    assert risk(_at(setup, (7, 7), math.pi), 0, np.random.default_rng(0)) == 0.0  # stay: no slip
    # the same generator state, the same risk, bit for bit
    assert risk(_at(setup, (7, 7), math.pi), 3, np.random.default_rng(4)) == \
        risk(_at(setup, (7, 7), math.pi), 3, np.random.default_rng(4))


def test_slip_risk_is_zero_where_every_outcome_stays_in_the_cell(setup):
    from estimation.maze.active import SlipRisk
    lay = setup.lay
    free = set(lay.free_cells)
    moves = {1: (-1, 0), 2: (0, 1), 3: (1, 0), 4: (0, -1)}
    pocket = next(((r, c), a) for r, c in lay.free_cells for a in moves
                  if all((r + moves[o][0], c + moves[o][1]) not in free for o in (a, left_of(a), right_of(a))))
    risk = SlipRisk(setup, n=50, m=10)
    rng = np.random.default_rng(0)
    before = rng.bit_generator.state
    assert risk(_at(setup, pocket[0], 0.0), pocket[1], rng) == 0.0
    # it drew the moves only, not the readings: nothing to tell apart
    after = np.random.default_rng(0)
    sample_motion(np.tile(_at(setup, pocket[0], 0.0), (50, 1)), pocket[1], after, walls=setup.walls, slip=setup.slip)
    assert rng.bit_generator.state == after.bit_generator.state != before


def test_slip_risk_refuses_more_readings_than_poses(setup):
    from estimation.maze.active import SlipRisk
    for n, m in ((10, 11), (10, 0)):
        with pytest.raises(ValueError, match=f"^SlipRisk needs 1 <= m <= n, got m = {m}, n = {n}$"):
            SlipRisk(setup, n=n, m=m)


class _FakeRisk:
    calls: list = []

    def __init__(self, setup, **kw):
        pass

    def __call__(self, pose, action, rng):
        _FakeRisk.calls.append((tuple(np.round(pose, 6)), action))
        return 0.0 if action == _FakeRisk.best else 0.5


def _first_move(monkeypatch, best=-1, **cfg_kw):
    """The chooser's first move from (5, 5) of the labyrinth, the fake risk least for the open
    move ``moves[best]``: ``(move, open moves, layout)``."""
    import estimation.maze.active as active
    from estimation.maze.problem import open_moves
    from testbed.localize import LocalizeConfig, active_chooser
    monkeypatch.setattr(active, "SlipRisk", _FakeRisk)
    cfg = LocalizeConfig(layout="labyrinth", **cfg_kw)
    setup = cfg.setup()
    obs, info = setup.env.reset(seed=0, options={"start": (5, 5)})
    moves = open_moves(obs, setup.lay.cell_size)
    _FakeRisk.best = moves[best]
    _FakeRisk.calls.clear()
    choose = active_chooser(setup, cfg)(0)
    return choose(0, obs, info), moves, setup.lay


def test_a_localised_robot_takes_the_move_least_likely_to_be_fooled(monkeypatch):
    # a known start: the HMM's belief is a point mass, localised
    for best in (0, -1):
        a, moves, lay = _first_move(monkeypatch, best=best)
        assert len(moves) >= 2 and a == moves[best]
        assert [c[1] for c in _FakeRisk.calls] == moves  # each open move once
        x, y = lay.cell_to_world((5, 5))
        assert all(c[0] == (round(x, 6), round(y, 6), 0.0) for c in _FakeRisk.calls)  # from the centre, yaw 0


def test_with_confidence_1_the_robot_never_counts_as_localised(monkeypatch):
    a, moves, _ = _first_move(monkeypatch, active_confidence=1.0)
    assert _FakeRisk.calls == [] and a in moves


def test_a_robot_lost_among_look_alikes_follows_the_telling_path(monkeypatch):
    import learning.pomdp as pomdp
    seen = []

    def fake_path(model, states, actions, depth=16):
        seen.append((list(states), tuple(actions)))
        return [NORTH, EAST]

    monkeypatch.setattr(pomdp, "telling_path", fake_path)
    a, _, lay = _first_move(monkeypatch, global_localization=True)
    assert a == NORTH and _FakeRisk.calls == []
    (states, actions), = seen
    assert len(states) == 2 and actions == (1, 2, 3, 4)
    from learning.pomdp import maze_pomdp
    symbol = maze_pomdp(lay, slip=0.2, flip=0.1).O[0].argmax(axis=1)
    assert symbol[states[0]] == symbol[states[1]] == symbol[lay.cell_index((5, 5))]


def test_slip_risk_defaults_and_its_noise_are_the_setups(setup):
    from estimation.maze.active import SlipRisk
    risk = SlipRisk(setup)
    assert (risk.n, risk.m, len(risk.angles)) == (300, 60, 8)
    for noise, given in ((risk.truth, setup.noise), (risk.model, setup.model_noise)):
        assert noise.z_max == setup.walls.range_max
        assert {k: getattr(noise, k) for k in given} == given
    one = SlipRisk(setup, n=1, m=1)  # the least lookahead there is
    assert one(_at(setup, (7, 7), math.pi), 3, np.random.default_rng(0)) in (0.0, 1.0)


def test_slip_risk_looks_ahead_with_the_motion_model_it_is_given(setup, monkeypatch):
    import estimation.maze.active as active
    from estimation.maze.active import SlipRisk
    seen = []

    def spy(particles, action, rng, **kw):
        seen.append((particles.dtype, particles.shape, kw["model"]))
        return sample_motion(particles, action, rng, **kw)

    monkeypatch.setattr(active, "sample_motion", spy)
    exact = MotionModel.exact()
    SlipRisk(setup, n=20, m=5, motion=exact)([5, 5, 0], 2, np.random.default_rng(0))  # an integer pose
    assert seen == [(np.float64, (20, 3), exact)]


def test_the_lookahead_reads_each_pose_as_the_range_table_does(setup):
    from estimation.maze.active import SlipRisk
    from estimation.maze.range_models import beam_angles
    risk = SlipRisk(setup, n=40, m=5)
    after, expected, cell = risk.outcomes(_at(setup, (7, 7), math.pi), 3, np.random.default_rng(2))
    angles = beam_angles(8)
    for pose, scan in zip(after, expected):
        assert scan.tolist() == setup.table.expected(np.full(8, pose[0]), np.full(8, pose[1]), pose[2] + angles).tolist()
    assert not np.allclose(expected[:, 1], expected[:, 7])  # the beams go anticlockwise, not mirrored
    # cells: one index per cell reached, the same index for the same cell
    where = [setup.lay.world_to_cell(x, y) for x, y in after[:, :2]]
    assert len(set(where)) == cell.max() + 1 >= 2
    assert all((where[i] == where[j]) == (cell[i] == cell[j]) for i in range(40) for j in range(40))


def test_the_lookahead_cells_follow_the_cell_size():
    from estimation.maze.active import SlipRisk
    from estimation.maze.problem import MazeSetup
    from sim.layouts import load_layout
    big = MazeSetup(load_layout("grid3x3", cell_size=2.0), slip=0.4)
    x, y = big.lay.cell_to_world((1, 1))
    after, _, cell = SlipRisk(big, n=200, m=5).outcomes([x, y, 0.0], 2, np.random.default_rng(0))
    where = [big.lay.world_to_cell(px, py) for px, py in after[:, :2]]
    assert len(set(where)) == cell.max() + 1 == 3  # east, and the veers north and south
    assert all((where[i] == where[j]) == (cell[i] == cell[j]) for i in range(0, 200, 7) for j in range(0, 200, 11))


def test_fooled_counts_readings_whose_heaviest_cell_is_another_by_hand():
    from estimation.maze.active import fooled
    cell = np.array([0, 0, 1])
    # reading 0: cell 0 holds e^0 + e^-1 = 1.37 against e^-0.5 = 0.61, right; reading 1 from cell 1:
    # cell 0 holds e^-2 + e^-2 = 0.27 against e^-1 = 0.37, right; reading 2 from cell 1: fooled
    ll = np.array([[0.0, -1.0, -0.5], [-2.0, -2.0, -1.0], [0.0, 0.0, -0.2]])
    assert fooled(ll, cell, np.array([0, 1, 1])) == pytest.approx(1 / 3)
    # each row shifted by its own maximum: likelihoods far below e^-745 still compare
    far = np.array([[0.0, -1.0, -3.0], [-1000.0, -1001.0, -999.0]])
    assert fooled(far, cell, np.array([0, 1])) == 0.0
    assert fooled(far + 800.0, cell, np.array([0, 1])) == 0.0


def test_with_m_equal_to_n_every_lookahead_pose_reads_once():
    # three outcomes that read alike, two of them in cell 0: a reading of the one in cell 1 is
    # always fooled (cell 0 holds twice its mass), one of cell 0 never is. Read without
    # replacement, each outcome once, the risk is 1/3 whatever the draw; with replacement it
    # would be 0, 1/3, 2/3 or 1 by the draw.
    class Alike(SlipRisk):
        def outcomes(self, pose, action, rng):
            return np.zeros((3, 3)), np.full((3, 8), 1.5), np.array([0, 0, 1])

    risk = Alike(MazeSetup("labyrinth"), n=3, m=3)
    assert [risk(np.zeros(3), 1, np.random.default_rng(s)) for s in range(12)] == [1 / 3] * 12
