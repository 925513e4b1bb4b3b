"""Recording learning runs with :class:`sim.recording.Recorder`.

- :func:`episode_logger` — a ``train`` callback that logs each episode's return, length and ε/τ
  on the ``episode`` timeline as it ends (so a run stopped early keeps its curves);
- :func:`log_q_table` — the Q-table as a tensor (``/learning/q``);
- :func:`log_policy_arrows` — on a maze with the cell discretiser, the greedy policy as one
  arrow per cell (``/world/policy``; a dot where the greedy action is to stay).
"""

from __future__ import annotations

import numpy as np
import rerun as rr

from sim.layouts import MOVES
from sim.recording import Recorder

from .agents import TabularAgent


def episode_logger(recorder: Recorder, agent: TabularAgent, prefix: str = "episodes"):
    """A ``callback(episode, stats)`` for :func:`learning.train` that records every episode."""
    def callback(_: int, stats: dict) -> None:
        ep = agent.episodes - 1  # the agent's own clock: continues across resumed runs
        recorder.scalars(f"{prefix}/return", stats["return"], episode=ep)
        recorder.scalars(f"{prefix}/length", float(stats["length"]), episode=ep)
        recorder.scalars(f"{prefix}/{agent.policy.param or 'param'}", float(stats["param"]), episode=ep)
    return callback


def log_q_table(recorder: Recorder, agent: TabularAgent, **times) -> None:
    q = np.array(agent.q, dtype=np.float64)  # a copy: the table keeps changing after this call
    if times:
        recorder.log("learning/q", rr.Tensor(q, dim_names=["state", "action"]), **times)
    else:
        recorder.static("learning/q", rr.Tensor(q, dim_names=["state", "action"]))


def log_policy_arrows(recorder: Recorder, agent: TabularAgent, layout, headings: int = 1, z: float = 0.35) -> None:
    """One arrow per free cell along the greedy action (heading bin 0 when the state has headings)."""
    origins, vectors = [], []
    s = layout.cell_size
    for cell in layout.free_cells:
        state = layout.cell_index(cell) * headings
        a = int(np.argmax(agent.q[state]))
        x, y = layout.cell_to_world(cell)
        dr, dc = MOVES[a]
        origins.append((x - 0.2 * s * dc, y + 0.2 * s * dr, z))
        vectors.append((0.4 * s * dc, -0.4 * s * dr, 0.0))
    recorder.static("world/policy", rr.Arrows3D(origins=np.array(origins), vectors=np.array(vectors),
                                                colors=[(20, 160, 60)], radii=0.03))
