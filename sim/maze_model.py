"""The maze as a tabular model, in gymnasium's toy-text format ``P[s][a] = [(p, s', r, terminated), …]``.

States are the layout's free-cell indices; actions and rewards are ``Maze-v0``'s
(stay, N, E, S, W; move −1, stay −5, bump −5, goal +100 and absorbing), and with
``slip=p`` a move veers left or right with probability p/2 each — the model that the
MuJoCo maze realises by physics (tested against it). Planning and Monte Carlo
evaluation use it as the exact reference.
"""

from __future__ import annotations

from .layouts import STAY, Layout, left_of, load_layout, right_of


def tabular_model(layout: str | Layout, *, slip: float = 0.0, reward_move: float = -1.0,
                  reward_stay: float = -5.0, reward_bump: float = -5.0, reward_goal: float = 100.0) -> dict:
    """``P[s][a]`` for the layout (see the module docstring); goal cells are absorbing."""
    if not 0.0 <= slip <= 1.0:
        raise ValueError(f"slip must be a probability in [0, 1], got {slip!r}")
    lay = load_layout(layout)
    P: dict[int, dict[int, list]] = {}
    for cell in lay.free_cells:
        s = lay.cell_index(cell)
        P[s] = {}
        for a in range(5):
            if cell in lay.goals:
                P[s][a] = [(1.0, s, 0.0, True)]
                continue
            if a == STAY:
                P[s][a] = [(1.0, s, reward_stay, False)]
                continue
            outcomes: dict[int, list] = {}
            for move, p in ((a, 1.0 - slip), (left_of(a), slip / 2), (right_of(a), slip / 2)):
                if p == 0.0:
                    continue
                nxt = lay.step(cell, move)
                s2 = lay.cell_index(nxt)
                if nxt in lay.goals:
                    r, done = reward_goal, True
                elif nxt == cell:
                    r, done = reward_bump, False
                else:
                    r, done = reward_move, False
                if s2 in outcomes:
                    outcomes[s2][0] += p
                else:
                    outcomes[s2] = [p, r, done]
            P[s][a] = [(p, s2, r, done) for s2, (p, r, done) in outcomes.items()]
    return P
