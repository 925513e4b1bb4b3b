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
