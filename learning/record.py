"""Recording learning runs, and reading them back: the entity paths ``learning`` owns.

Written with a :class:`sim.recording.Recorder`:

==============================  ===============================================================
``/episodes/return``            each training episode's return, on the ``episode`` timeline
``/episodes/length``            its length in steps
``/episodes/<epsilon|tau>``     the exploration parameter in force (``param`` when greedy)
``/learning/eval/return``       each greedy evaluation episode's return, ``eval_episode`` timeline
``/learning/eval/length``       … its length, and ``/learning/eval/success`` (1 or 0)
``/learning/q``                 the final Q-table, a static tensor (state × action)
``/world/policy``               on a maze with the cell discretiser: the greedy move per cell
==============================  ===============================================================

The episode index is the agent's own clock (``agent.episodes``), which goes on across
resumed runs. :func:`read_learning` reads all of it back from a
:class:`sim.recording.Recording`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
import rerun as rr

from sim.layouts import MOVES
from sim.recording import Recorder

from .agents import TabularAgent
from .train import EvalResult

EPISODES, EVAL, Q_TABLE, POLICY = "episodes", "learning/eval", "learning/q", "world/policy"


def episode_logger(recorder: Recorder, agent: TabularAgent):
    """A ``callback(episode, stats)`` for :func:`learning.train` that records each episode as it
    ends (so a run stopped early keeps its curves) and keeps ``recorder.progress`` current."""
    param = agent.policy.param or "param"

    def callback(_: int, stats: dict) -> None:
        ep = agent.episodes - 1
        recorder.scalars(f"{EPISODES}/return", stats["return"], episode=ep)
        recorder.scalars(f"{EPISODES}/length", float(stats["length"]), episode=ep)
        recorder.scalars(f"{EPISODES}/{param}", float(stats["param"]), episode=ep)
        recorder.progress["episodes"] = agent.episodes
    return callback


def log_evaluation(recorder: Recorder, evaluation: EvalResult) -> None:
    """Every greedy evaluation episode: return, length and success."""
    idx = np.arange(len(evaluation.returns))
    recorder.columns(f"{EVAL}/return", evaluation.returns, eval_episode=idx)
    recorder.columns(f"{EVAL}/length", evaluation.lengths, eval_episode=idx)
    recorder.columns(f"{EVAL}/success", evaluation.successes.astype(np.float64), eval_episode=idx)


def log_q_table(recorder: Recorder, agent: TabularAgent) -> None:
    q = np.array(agent.q, dtype=np.float64)  # a copy: the table keeps changing after this call
    recorder.static(Q_TABLE, rr.Tensor(q, dim_names=["state", "action"]))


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
    recorder.static(POLICY, rr.Arrows3D(origins=np.array(origins), vectors=np.array(vectors),
                                        colors=[(20, 160, 60)], radii=0.03))


@dataclass
class LearningLog:
    """A learning run read back from its recording."""

    episodes: np.ndarray  # the training episodes' indexes
    returns: np.ndarray
    lengths: np.ndarray
    param_name: str | None
    param: np.ndarray | None
    eval_returns: np.ndarray  # empty when the run ended before evaluating
    eval_lengths: np.ndarray
    eval_success: np.ndarray
    q: np.ndarray | None  # None when the run ended before writing it

    @property
    def train_steps(self) -> int:
        return int(self.lengths.sum())

    @property
    def eval_steps(self) -> int:
        return int(self.eval_lengths.sum())


def read_learning(rec) -> LearningLog | None:
    """The learning run in a :class:`sim.recording.Recording`; None when it holds none."""
    if f"/{EPISODES}/return" not in rec.entities:
        return None
    ep, ret = rec.series(f"{EPISODES}/return")
    _, length = rec.series(f"{EPISODES}/length")
    param_name, param = None, None
    for e in rec.entities:
        if e.startswith(f"/{EPISODES}/") and e.rsplit("/", 1)[1] not in ("return", "length"):
            param_name = e.rsplit("/", 1)[1]
            param = rec.series(e)[1][:, 0]

    def ev(name):
        e = f"/{EVAL}/{name}"
        return rec.series(e)[1][:, 0] if e in rec.entities else np.zeros(0)

    q = rec.tensor(Q_TABLE) if f"/{Q_TABLE}" in rec.entities else None
    return LearningLog(ep, ret[:, 0], length[:, 0].astype(np.int64), param_name, param, ev("return"),
                       ev("length").astype(np.int64), ev("success").astype(bool), q)


# -- navigation on a belief ----------------------------------------------------------------------
NAVIGATE = "navigate"


def log_navigation_walk(recorder: Recorder, layout, episode, action_names) -> None:
    """One policy's run from one start (``testbed navigate``), under ``/navigate/SEED/POLICY``, on
    the ``step`` timeline: ``pose`` ``[x, y, yaw]``, ``belief`` (the cells' probabilities, a
    tensor, and ``belief/map``, a picture with the true cell outlined), ``error`` (the believed
    position's distance from the truth), and for each move ``action`` and ``values`` (the
    policy's score of each action; NaN for an action it would never take)."""
    from sim.maze_model import belief_image

    base = f"{NAVIGATE}/{episode.seed}/{episode.policy.replace('/', '_')}"
    T = len(episode.poses)
    steps = np.arange(T)
    recorder.columns(f"{base}/pose", episode.poses, step=steps)
    recorder.columns(f"{base}/error", episode.errors, step=steps)
    if episode.steps:
        recorder.columns(f"{base}/action", episode.actions.astype(np.float64), step=steps[:-1])
        recorder.columns(f"{base}/values", np.where(np.isfinite(episode.values), episode.values, np.nan),
                         step=steps[:-1])
    recorder.static(f"{base}/actions", rr.TextDocument(", ".join(action_names)))
    for t in range(T):
        b = np.array(episode.beliefs[t], dtype=np.float64)
        recorder.log(f"{base}/belief", rr.Tensor(b), step=t)
        recorder.log(f"{base}/belief/map", rr.Image(belief_image(layout, b, int(episode.cells[t]))), step=t)
    recorder.flush()


def log_navigation_summary(recorder: Recorder, rows: list[dict], keys) -> None:
    """``/navigate/summary/POLICY``: the figures ``keys`` of each policy's row, at step 0."""
    for row in rows:
        recorder.row(f"{NAVIGATE}/summary/{row['policy'].replace('/', '_')}", row, keys)


def read_navigation(rec) -> dict | None:
    """``{"runs": {seed: {policy: {"pose", "error", "action", "values", "beliefs"}}}, "summary": {policy:
    [...]}}`` from a navigation recording; None when it holds none."""
    prefix = f"/{NAVIGATE}/"
    runs: dict = {}
    summary = {}
    for entity in rec.entities:
        if not entity.startswith(prefix):
            continue
        # rerun escapes a path's special characters (learned:PATH is kept as learned\:PATH): the names as written
        parts = [re.sub(r"\\(.)", r"\1", part) for part in entity[len(prefix):].split("/")]
        if parts[0] == "summary" and len(parts) == 2:
            summary[parts[1]] = rec.series(entity)[1][-1]
        elif parts[0].isdigit() and len(parts) == 3 and parts[2] in ("pose", "error", "action", "values"):
            runs.setdefault(int(parts[0]), {}).setdefault(parts[1], {})[parts[2]] = rec.series(entity)[1]
        elif parts[0].isdigit() and len(parts) == 3 and parts[2] == "belief":
            runs.setdefault(int(parts[0]), {}).setdefault(parts[1], {})["beliefs"] = np.array(rec.tensors(entity)[1])
    if not runs and not summary:
        return None
    return {"runs": dict(sorted(runs.items())), "summary": summary}
