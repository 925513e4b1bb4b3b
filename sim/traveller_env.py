"""``testbed/LostTraveller-v0``: the lost traveller's old town as a reward-matrix world, no physics.

States are the squares A–F (0–5); the action is the square to move to
(``Discrete(6)``). The doors are read from the ``old_town`` maze layout, so the
story and the MuJoCo maze share one map: A–B, B–C, B–D, C–D, C–F, D–E, E–F.

Rewards: ``reward_stay`` (−5) for staying put, ``reward_goal`` (+100) for moving
into F (from C or E), ``reward_door`` (0) for any other move through a door. A
move along no door leaves the traveller where it is and costs as much as
staying. F is absorbing: reaching it terminates the episode.
``info["action_mask"]`` marks the allowed moves (``int8``, as in Taxi).
``reset()`` starts in a uniformly random square other than F;
``reset(options={"start": "A"})`` picks one.

Example::

    import gymnasium as gym, sim
    env = gym.make("testbed/LostTraveller-v0")
    s, info = env.reset(seed=0, options={"start": "A"})
    s, r, terminated, truncated, info = env.step(1)   # A -> B
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .layouts import load_layout
from .maze_env import check_action

SQUARES = "ABCDEF"
GOAL = SQUARES.index("F")


def reward_matrix(layout: str = "old_town", *, reward_stay: float = -5.0, reward_door: float = 0.0,
                  reward_goal: float = 100.0) -> np.ndarray:
    """The story's reward matrix ``R[s, s']``: NaN where no door joins s and s' (the book's "−")."""
    doors = load_layout(layout).doors()
    n = len(SQUARES)
    R = np.full((n, n), np.nan)
    for i in range(n):
        R[i, i] = reward_stay
    for a, b in doors:
        i, j = SQUARES.index(a), SQUARES.index(b)
        R[i, j] = reward_goal if j == GOAL else reward_door
        R[j, i] = reward_goal if i == GOAL else reward_door
    return R


class LostTravellerEnv(gym.Env):
    """The reward-matrix world of the lost-traveller story (see the module docstring)."""

    metadata = {"render_modes": []}

    def __init__(self, reward_stay: float = -5.0, reward_door: float = 0.0, reward_goal: float = 100.0):
        self.R = reward_matrix(reward_stay=reward_stay, reward_door=reward_door, reward_goal=reward_goal)
        self.reward_stay = float(reward_stay)
        self.mask = (~np.isnan(self.R)).astype(np.int8)
        self.observation_space = spaces.Discrete(len(SQUARES))
        self.action_space = spaces.Discrete(len(SQUARES))
        self.s = 0

    def P(self, s: int, a: int) -> tuple[int, float, bool]:
        """The deterministic model: next state, reward, terminated."""
        if np.isnan(self.R[s, a]):
            return s, self.reward_stay, False
        return a, float(self.R[s, a]), a == GOAL

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        start = (options or {}).get("start")
        if start is None:
            self.s = int(self.np_random.integers(len(SQUARES) - 1))  # any square but F
        else:
            if isinstance(start, str) and start in tuple(SQUARES):  # one letter: "" and "AB" are in SQUARES too
                start = SQUARES.index(start)
            if not isinstance(start, (int, np.integer)) or isinstance(start, bool) or not 0 <= start < len(SQUARES):
                raise ValueError(f"options['start'] must be a square 'A'-'F' or 0-5, got {start!r}")
            self.s = int(start)
        return self.s, {"action_mask": self.mask[self.s].copy(), "square": SQUARES[self.s]}

    def step(self, action):
        a = check_action(action, len(SQUARES))
        self.s, reward, terminated = self.P(self.s, a)
        return self.s, reward, terminated, False, {"action_mask": self.mask[self.s].copy(), "square": SQUARES[self.s]}
