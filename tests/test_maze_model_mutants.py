"""sim/maze_model.py by hand on grid3x3 (``S..`` / ``.#.`` / ``..G``, free cells 0 (0, 0), 1 (0, 1),
2 (0, 2), 3 (1, 0), 4 (1, 2), 5 (2, 0), 6 (2, 1), 7 (2, 2) the goal): the tabular MDP's outcomes and
rewards, the wall symbols and their readings, the sensor and transition matrices, the belief
picture (tests/MUTANTS.md: the mutants these kill)."""

import math

import numpy as np
import pytest

from sim.layouts import load_layout
from sim.maze_model import (
    DIRECTIONS,
    belief_image,
    read_symbol,
    sensor_matrix,
    tabular_model,
    transition_matrix,
    wall_symbol,
)

N, E, S, W = 1, 2, 3, 4
REWARDS = {"reward_move": -2.0, "reward_stay": -3.0, "reward_bump": -4.0, "reward_goal": 50.0}


@pytest.fixture(scope="module")
def lay():
    return load_layout("grid3x3")


def _same(got, want):
    assert len(got) == len(want), got
    for (p, s, r, d), (p2, s2, r2, d2) in zip(got, want):
        assert (s, r, d) == (s2, r2, d2) and type(d) is bool and p == pytest.approx(p2, abs=1e-12), got


def test_the_tabular_model_by_hand(lay):
    P = tabular_model("grid3x3", slip=0.2, **REWARDS)
    assert sorted(P) == list(range(8)) and all(sorted(P[s]) == [0, 1, 2, 3, 4] for s in P)
    for a in range(5):  # the goal absorbs, reward 0
        assert P[7][a] == [(1.0, 7, 0.0, True)]
    assert P[0][0] == [(1.0, 0, -3.0, False)]
    # north from (0, 0): the wall (0.8), veering west the wall too (0.1), east to (0, 1) (0.1)
    _same(P[0][N], [(0.9, 0, -4.0, False), (0.1, 1, -2.0, False)])
    _same(P[0][E], [(0.8, 1, -2.0, False), (0.1, 0, -4.0, False), (0.1, 3, -2.0, False)])
    # south from (1, 2) into the goal; veering east or west a bump
    _same(P[4][S], [(0.8, 7, 50.0, True), (0.2, 4, -4.0, False)])
    # east from (2, 1) into the goal, veering north into the centre's wall, south the outer one
    _same(P[6][E], [(0.8, 7, 50.0, True), (0.2, 6, -4.0, False)])
    # west from (0, 1): veering south (the centre) and north (the outer wall) both bump, one outcome
    _same(P[1][W], [(0.8, 0, -2.0, False), (0.2, 1, -4.0, False)])
    # the defaults: move -1, stay -5, bump -5, goal +100, no slip
    d = tabular_model(lay)
    assert d[0][0] == [(1.0, 0, -5.0, False)]
    assert d[0][N] == [(1.0, 0, -5.0, False)] and d[0][E] == [(1.0, 1, -1.0, False)]
    assert d[4][S] == [(1.0, 7, 100.0, True)]


def test_the_slip_bounds():
    assert tabular_model("grid3x3", slip=0.0)[0][E] == [(1.0, 1, -1.0, False)]
    full = tabular_model("grid3x3", slip=1.0)  # always veers: north from (0, 0) is west or east
    _same(full[0][N], [(0.5, 0, -5.0, False), (0.5, 1, -1.0, False)])
    for bad in (-0.1, 1.1):
        with pytest.raises(ValueError) as e:
            tabular_model("grid3x3", slip=bad)
        assert str(e.value) == f"slip must be a probability in [0, 1], got {bad!r}"


def test_wall_symbols_by_hand(lay):
    assert DIRECTIONS == (N, E, S, W)
    # bit 0 north, 1 east, 2 south, 3 west
    assert [wall_symbol(lay, c) for c in lay.free_cells] == [9, 5, 3, 10, 10, 12, 5, 6]
    assert wall_symbol(lay, [0, 0]) == 9


def _obs(ranges, yaw=0.0):
    return np.array([9.0, 9.0, 0.0, 0.0, yaw, *ranges])


def test_read_symbol_by_hand():
    # four beams at yaw 0: east, north, west, south; a wall is a reading under 0.75 of a cell
    assert read_symbol(_obs([1.0, 0.2, 0.75, 0.7])) == 0b0101  # north and south; 0.75 is no wall
    assert read_symbol(_obs([0.74, 0.74, 0.74, 0.74])) == 15
    assert read_symbol(_obs([1.4, 1.6, 1.5, 3.0]), 2.0) == 0b0010  # 1.5 m of a 2 m cell
    assert read_symbol(_obs([1.0, 0.2, 0.75, 0.7]), threshold=0.8) == 0b1101
    assert read_symbol(_obs([1.0, 0.2, 0.75, 0.7]), threshold=0.5) == 0b0001
    assert read_symbol(_obs([0.1, 1.0, 1.0, 1.0], yaw=0.5 * math.pi)) == 0b0001  # beam 0 points north
    assert read_symbol(_obs([1.0, 0.1, 1.0, 1.0], yaw=0.5 * math.pi)) == 0b1000  # beam 1 west
    assert read_symbol(_obs([1.0, 1.0, 1.0, 0.1], yaw=0.5 * math.pi)) == 0b0010  # beam 3 east
    # the nearest beam, rounded: at yaw -0.9 north is 1.57 beams round (beam 2)
    assert read_symbol(_obs([1.0, 1.0, 0.1, 1.0], yaw=-0.9)) == 0b0001
    eight = [1.0] * 8
    eight[2], eight[4] = 0.1, 0.1  # north and west of eight beams 45 degrees apart
    assert read_symbol(_obs(eight)) == 0b1001
    assert read_symbol(_obs([0.1])) == 15
    assert read_symbol([0, 0, 0, 0, 0.0, 1.0, 0.1, 1.0, 1.0]) == 0b0001  # a list
    with pytest.raises(ValueError) as e:
        read_symbol(np.zeros(5))
    assert str(e.value) == "obs must hold at least one range after [x, y, vx, vy, yaw], got 5 values"


def test_the_sensor_matrix_by_hand(lay):
    B = sensor_matrix(lay, 0.1)
    assert B.shape == (8, 16)
    assert B[0, 9] == pytest.approx(0.9**4) and B[0, 8] == pytest.approx(0.9**3 * 0.1)
    assert B[0, 6] == pytest.approx(0.1**4) and B[0, 0] == pytest.approx(0.9**2 * 0.1**2)
    assert B[7, 6] == pytest.approx(0.9**4) and B[7, 7] == pytest.approx(0.9**3 * 0.1)
    np.testing.assert_allclose(B.sum(axis=1), 1.0)
    exact = sensor_matrix(lay, 0.0)
    assert exact[3].tolist() == [1.0 if o == 10 else 0.0 for o in range(16)]
    for bad in (0.5, -0.01):
        with pytest.raises(ValueError) as e:
            sensor_matrix(lay, bad)
        assert str(e.value) == f"flip must be in [0, 0.5), got {bad!r}"
    assert sensor_matrix(lay, 0.49)[0, 9] == pytest.approx(0.51**4)


def test_the_transition_matrix_by_hand(lay):
    assert transition_matrix(lay, 0, 0.2).tolist() == np.eye(8).tolist()
    A = transition_matrix(lay, N, 0.2)
    assert A.shape == (8, 8)
    assert A[0, 0] == pytest.approx(0.9) and A[0, 1] == pytest.approx(0.1) and A[0].sum() == pytest.approx(1.0)
    # from the goal the walk goes on: north to (1, 2), west to (2, 1), east a bump
    assert A[7, 4] == pytest.approx(0.8) and A[7, 6] == pytest.approx(0.1) and A[7, 7] == pytest.approx(0.1)
    A = transition_matrix(lay, E, 0.0)
    assert A[0, 1] == 1.0 and A[2, 2] == 1.0 and A[6, 7] == 1.0 and A.sum() == 8.0


def test_the_belief_image_by_hand(lay):
    b = np.zeros(8)
    b[0], b[1] = 0.5, 0.25
    img = belief_image(lay, b, scale=1)
    assert img.shape == (3, 3, 3) and img.dtype == np.uint8
    assert img[1, 1].tolist() == [70, 70, 70]  # the wall
    assert img[0, 0].tolist() == [255, 0, 0] and img[0, 1].tolist() == [255, 127, 127]
    assert img[2, 2].tolist() == [255, 255, 255]
    assert belief_image(lay, np.zeros(8), scale=1)[0, 0].tolist() == [255, 255, 255]
    big = belief_image(lay, b, true_cell=1, scale=12)  # cell (0, 1): pixels 0-11 by 12-23, a 2-pixel border
    assert big.shape == (36, 36, 3)
    blue, red = [0, 90, 255], [255, 127, 127]
    for y, x in [(0, 12), (1, 12), (11, 23), (10, 22), (5, 12), (5, 13), (5, 22), (5, 23), (0, 17), (1, 17),
                 (10, 17), (11, 17)]:
        assert big[y, x].tolist() == blue, (y, x)
    for y, x in [(2, 14), (9, 21), (5, 17), (2, 17), (9, 17), (5, 14), (5, 21)]:
        assert big[y, x].tolist() == red, (y, x)
    assert big[0, 11].tolist() == [255, 0, 0] and big[12, 12].tolist() == [70, 70, 70]
    assert big[15, 22].tolist() == [70, 70, 70]  # the border stops at the cell's bottom
    mid = belief_image(lay, b, true_cell=4, scale=12)  # cell (1, 2): pixels 12-23 by 24-35
    for y, x in [(12, 24), (17, 24), (17, 25), (17, 34), (17, 35), (12, 30), (23, 30), (22, 30)]:
        assert mid[y, x].tolist() == blue, (y, x)
    assert mid[17, 30].tolist() == [255, 255, 255] and mid[11, 35].tolist() == [255, 255, 255]
    assert big[0, 24].tolist() == [255, 255, 255]
    assert (belief_image(lay, b, scale=12) == big).sum() < big.size
    assert belief_image(lay, b).shape == (36, 36, 3)  # 12 pixels a cell by default
    small = belief_image(lay, b, true_cell=0, scale=5)  # a border of at least one pixel
    assert small[0, 0].tolist() == blue and small[1, 1].tolist() == [255, 0, 0] and small[4, 4].tolist() == blue
    with pytest.raises(ValueError) as e:
        belief_image(lay, np.zeros(7))
    assert str(e.value) == "belief must have one entry per free cell, shape (8,), got (7,)"
