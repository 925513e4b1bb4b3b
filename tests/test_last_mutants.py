"""Inputs on the exact edges that the last open mutants of hmm.py, range_models.py and mcl.py
turn on: an HMM block whose scale is exactly the rescaling threshold, a block left unscaled
before a steep step, a float32 reading equal to float32(z_max) below z_max, and a turn of
exactly a turn bin's edge (tests written against mutmut's survivors, each checked by hand
against its mutant)."""

import math

import numpy as np
import pytest

from estimation import hmm
from estimation.hmm import backward, forward
from estimation.maze.mcl import TURN_EDGES, MotionModel, measure_turns, sample_motion
from estimation.maze.range_models import LikelihoodField, WallMap
from sim.layouts import EAST, load_layout

# --- estimation/hmm.py: the numpy fallback's block rescaling ----------------------------------------
# Two states that never change (A = I, so every product below is exact), state 1 a rare one.
# Symbols: 0 "dim" (d in both states), 1 seen only from state 1, 2 neutral (1/2 in both),
# 3 the tuned block end (e in both), 4 "skew" (1/2 from state 0, 1e-45 from state 1).
_RARE = 1e-45


def _tuned(x0: float) -> float:
    """The emission e for which x0 * e is exactly the threshold 1e-280 in binary64."""
    e = hmm._TINY / x0
    for _ in range(200):
        if x0 * e == hmm._TINY:
            return e
        e = float(np.nextafter(e, 1.0 if x0 * e < hmm._TINY else 0.0))
    raise AssertionError("no emission gives the threshold exactly")  # pragma: no cover


def _model(d: float, e: float):
    B = np.array([[d, 0.0, 0.5, e, 0.5],
                  [d, 0.5, 0.5, e, _RARE]])
    B[:, 2] = 1.0 - B[:, [0, 1, 3, 4]].sum(axis=1)
    return np.array([0.5, 0.5]), np.eye(2), B


def _brute_loglik(pi, B, obs):
    """log P(obs) for A = I: each state's own product of emissions, summed in log space."""
    logs = [math.log(pi[i]) + sum(math.log(B[i, o]) if B[i, o] > 0 else -math.inf for o in obs) for i in range(2)]
    top = max(logs)
    return top + math.log(sum(math.exp(v - top) for v in logs))


def test_a_forward_block_scaled_to_exactly_the_threshold_keeps_the_rare_state(monkeypatch):
    # obs[0] skews the filter to (1, 2e-45); steps 1-7 dim and step 8 tuned take the first block's
    # unnormalised sum to exactly 1e-280, where the rare state's share is below the smallest double.
    # The block must be redone step by step there (s > 1e-280 is what a one-off rescaling needs),
    # or the rare state is lost and step 9, which only it can emit, is called impossible.
    d = 1e-35
    x0 = 1.0
    for _ in range(7):
        x0 *= d
    e = _tuned(x0)
    pi, A, B = _model(d, e)
    obs = np.array([4] + [0] * 7 + [3, 1])
    assert x0 * e == 1e-280 and _RARE * x0 * e == 0.0  # the block's sum, and the rare state's share of it
    want = _brute_loglik(pi, B, obs)
    for numba in (hmm.numba, None):
        monkeypatch.setattr(hmm, "numba", numba)
        alpha, loglik = forward(pi, A, B, obs)
        assert loglik == pytest.approx(want, rel=1e-12)
        np.testing.assert_allclose(alpha[-1], [0.0, 1.0], rtol=1e-12)
        np.testing.assert_allclose(alpha[8], [1.0, 2 * _RARE], rtol=1e-12)


def test_a_backward_block_scaled_to_exactly_the_threshold_keeps_the_rare_state(monkeypatch):
    # beta[9] = 1; obs[9] skews it to (1/2, 1e-45), six dim steps and a tuned one bring beta[1]'s
    # maximum to exactly 1e-280, and obs[1] can only come from the rare state
    d = 3e-40
    x0 = 0.5
    for _ in range(6):
        x0 *= d
    e = _tuned(x0)
    _, A, B = _model(d, e)
    obs = np.array([2, 1, 3] + [0] * 6 + [4])
    assert x0 * e == 1e-280 and _RARE * (x0 / 0.5) * e == 0.0
    monkeypatch.setattr(hmm, "numba", None)
    beta = backward(A, B, obs)
    monkeypatch.undo()
    np.testing.assert_allclose(beta, backward(A, B, obs), rtol=1e-12)  # the same as the compiled one
    np.testing.assert_allclose(beta[0], [0.0, 1.0], rtol=1e-12)
    np.testing.assert_allclose(beta[1], [1.0, 2 * _RARE], rtol=1e-12)


def test_the_backward_blocks_rescaled_row_is_the_one_the_next_block_starts_from(monkeypatch):
    # T = 11: the first block (rows 9..2) ends near 1e-200, above the threshold, so beta[2] alone
    # is rescaled; obs[2] then has probability ~1e-150, which from an unscaled beta[2] would give
    # 1e-350, nothing, and an "impossible" sequence
    A = np.array([[0.7, 0.3], [0.2, 0.8]])
    B = np.array([[1e-25, 1e-150, 0.5], [2e-25, 3e-150, 0.25]])
    B[:, 2] = 1.0 - B[:, :2].sum(axis=1)
    obs = np.array([2, 2, 1] + [0] * 8)
    compiled = backward(A, B, obs)
    monkeypatch.setattr(hmm, "numba", None)
    np.testing.assert_allclose(backward(A, B, obs), compiled, rtol=1e-12)
    assert np.all(compiled > 0.1)  # every state can explain what follows: no row is lost


# --- estimation/maze/range_models.py: float32 readings ------------------------------------------------

def test_a_float32_reading_just_below_z_max_is_scored_as_its_value():
    # the 2 x 4 strip's z_max, hypot(4, 6) m, rounds down in float32: float32(z_max) is a reading
    # below z_max, and must be scored (an end point beyond the ring: z_rand / z_max), not skipped
    walls = WallMap(load_layout("S...\n.#.G"))
    field = LikelihoodField(walls, n_beams=4)
    top = np.float32(field.z_max)
    assert float(top) < field.z_max
    z = np.array([top, 1.0, 0.5, top], dtype=np.float32)
    poses = np.array([[0.5, 1.5, 0.0], [2.5, 0.5, 1.0], [3.5, 1.5, -2.0]])
    got = field.logpdf(poses, z)
    np.testing.assert_array_equal(got, field.logpdf(poses, z.astype(np.float64)))
    scored = field.logpdf(poses, np.array([np.inf, 1.0, 0.5, np.inf]))  # the same two beams, the others skipped
    np.testing.assert_allclose(got, scored + 2 * math.log(field.z_rand / field.z_max), rtol=1e-12)


# --- estimation/maze/mcl.py: a turn exactly on a bin's edge ---------------------------------------------

class _EdgeServo:
    """A stand-in Maze-v0 of 1 m cells whose robot sits at a cell's centre, moves east every time
    (the executed move) and ends each move at the next of ``yaws``: the commanded turn from yaw
    y to east is exactly −y."""

    def __init__(self, yaws):
        self.yaws, self.t, self.cell = yaws, 0, (0, 0)

        class unwrapped:
            class layout:
                cell_size = 1.0
        self.unwrapped = unwrapped

    def _obs(self):
        return np.array([0.5, 0.5, 0.0, 0.0, self.yaws[self.t % len(self.yaws)]])

    def reset(self, seed=None):
        return self._obs(), {"cell": self.cell}

    def step(self, a):
        self.t += 1
        self.cell = (0, 1) if self.cell == (0, 0) else (0, 0)
        return self._obs(), 0.0, False, False, {"cell": self.cell, "move": EAST}


def test_a_turn_exactly_on_a_bin_edge_is_binned_as_the_motion_model_looks_it_up():
    edges = (1.3, 1.8, 2.9)  # |0 - y| wraps to exactly y for these (0.3 cannot: pi - 0.3 rounds)
    _, _, count = measure_turns(_EdgeServo(edges), moves=30, seed=0)
    # an edge belongs to the bin above it, [1.3, 1.8) and so on, as sample_motion looks it up
    assert count[0].tolist() == [0, 0, 10, 10, 10] and count[1:].sum() == 0
    walls = WallMap(load_layout("S...\n.#.G"))
    share = tuple(tuple(0.1 * (j + 1) for j in range(len(TURN_EDGES) + 1)) for _ in range(4))
    model = MotionModel(turn_share=share, turn_sd=tuple((0.0,) * 5 for _ in range(4)), turn_sd_min=0.0,
                        alpha1=0, alpha2=0, alpha3=0, alpha4=0, position_sd=0, blocked_position_sd=0)
    for j, y in enumerate(edges, start=2):
        out = sample_motion(np.array([[0.5, 1.5, y]]), EAST, np.random.default_rng(0), walls=walls, slip=0.0,
                            model=model)
        assert out[0, 2] == pytest.approx(y - share[0][j] * y)  # bin j's share of the turn −y
