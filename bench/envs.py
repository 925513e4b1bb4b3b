"""Environment benchmark: physics speed and the per-step overhead of our environments.

Prints, in one run:
- raw ``mj_step`` steps/s on each model (one ``mj_step(m, d, nstep=N)`` call);
- ``Maze-v0`` and ``Cart-v0`` steps/s, unwrapped and through ``gymnasium.make``;
- the overhead per environment step in µs: the step's time minus the time of the same
  physics, i.e. the environment's own ``mj_step`` calls replayed from the very same states;
- gymnasium's ``InvertedPendulum-v5`` measured the same way, as the reference.

The replayed figure is a difference of two large numbers on physics-heavy worlds (the maze
spends ~100 µs in MuJoCo per step), so it also reports the overhead *in place*: the step's
time minus the time of its own ``mj_step`` calls timed where they run (same states, same cache).

Run: ``python bench/envs.py [--steps 3000] [--repeats 5]`` (needs ``pip install ".[bench]"``).
"""

from __future__ import annotations

import argparse
import sys
import time

import gymnasium as gym
import mujoco
import numpy as np

import sim  # noqa: F401

perf = time.perf_counter_ns


#: The MuJoCo calls an env makes that count as physics: stepping, and (Maze-v0) the kinematics and
#: rangefinders it computes once per move for the reported pose.
PHYSICS = ("mj_step", "mj_kinematics", "mj_sensorPos")


class _Tap:
    """Stands in for the ``mujoco`` module inside an env's module and records every physics call,
    with the state and the model's disable flags it started from."""

    def __init__(self, log: list):
        self._log = log
        self._spec = mujoco.mjtState.mjSTATE_INTEGRATION
        for name in PHYSICS:
            setattr(self, name, self._tap(name))

    def _tap(self, name):
        real = getattr(mujoco, name)

        def call(m, d, *args, **kw):
            state = np.empty(mujoco.mj_stateSize(m, self._spec))
            mujoco.mj_getState(m, d, state, self._spec)
            self._log.append((name, state, int(m.opt.disableflags), args, kw))
            real(m, d, *args, **kw)
        return call

    def __getattr__(self, name):
        return getattr(mujoco, name)


class _Stopwatch:
    """Stands in for ``mujoco`` inside an env's module and times each physics call where it runs."""

    def __init__(self):
        self.ns = 0
        self.calls = 0
        for name in PHYSICS:
            setattr(self, name, self._timed(getattr(mujoco, name)))

    def _timed(self, real):
        def call(m, d, *args, **kw):
            t0 = perf()
            real(m, d, *args, **kw)
            self.ns += perf() - t0
            self.calls += 1
        return call

    def __getattr__(self, name):
        return getattr(mujoco, name)


def _stopwatch_cost_ns() -> float:
    """What one stopwatched call costs beyond the call itself (subtracted from the in-place figure)."""
    class _Null:
        def mj_step(self, m, d, nstep=1):
            pass
    null = _Null()
    n = 20000
    t0 = perf()
    for _ in range(n):
        null.mj_step(None, None, nstep=1)
    t1 = perf()
    real = mujoco.mj_step
    try:  # the stopwatch around a no-op mj_step, for its own cost
        mujoco.mj_step = lambda m, d, nstep=1: None
        watch = _Stopwatch()  # binds the no-op
        for _ in range(n):
            watch.mj_step(None, None, nstep=1)
    finally:
        mujoco.mj_step = real
    t2 = perf()
    return max(0.0, ((t2 - t1) - (t1 - t0)) / n)


def _modules_of(env_id: str):
    if env_id.startswith("testbed/Maze"):
        import sim.maze_env as mod
    elif env_id.startswith("testbed/Cart"):
        import sim.cart_env as mod
    else:
        import gymnasium.envs.mujoco.mujoco_env as mod
    return mod


def _actions(env: gym.Env, n: int, seed: int) -> list:
    env.action_space.seed(seed)
    return [env.action_space.sample() for _ in range(n)]


def _run(env: gym.Env, actions: list, seed: int) -> tuple[float, int]:
    """Total ns spent inside ``step`` (resets excluded) and the number of steps."""
    env.reset(seed=seed)
    total = 0
    for a in actions:
        t0 = perf()
        _, _, term, trunc, _ = env.step(a)
        total += perf() - t0
        if term or trunc:
            env.reset()
    return total, len(actions)


def _record_physics(env_id: str, kwargs: dict, actions: list, seed: int) -> tuple[gym.Env, list]:
    """Run once with the tap in place: the env's own mj_step calls and the states they started from."""
    mod = _modules_of(env_id)
    log: list = []
    real = mod.mujoco
    mod.mujoco = _Tap(log)
    try:
        env = gym.make(env_id, **kwargs).unwrapped
        _run(env, actions, seed)
    finally:
        mod.mujoco = real
    return env, log


def _replay_ns(env: gym.Env, log: list) -> float:
    """ns of the recorded physics calls, replayed from their recorded states and flags (the
    setting of state and flags not counted)."""
    m, d = env.model, env.data
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    saved = int(m.opt.disableflags)
    total = 0
    for name, state, flags, args, kw in log:
        mujoco.mj_setState(m, d, state, spec)
        m.opt.disableflags = flags
        fn = getattr(mujoco, name)
        t0 = perf()
        fn(m, d, *args, **kw)
        total += perf() - t0
    m.opt.disableflags = saved
    return total


def _timer_ns() -> float:
    t = 0
    for _ in range(10000):
        t0 = perf()
        t += perf() - t0
    return t / 10000


def measure(env_id: str, kwargs: dict, steps: int, repeats: int, seed: int = 0) -> dict:
    """Live and replayed runs alternate, so drift on a shared machine hits both; medians of the pairs."""
    actions = _actions(gym.make(env_id, **kwargs), steps, seed)
    unwrapped = gym.make(env_id, **kwargs).unwrapped
    made = gym.make(env_id, **kwargs)
    replay_env, log = _record_physics(env_id, kwargs, actions, seed)
    timer = _timer_ns()
    raw, mk, phys = [], [], []
    for _ in range(repeats):
        raw.append(_run(unwrapped, actions, seed)[0] / steps - timer)
        phys.append(_replay_ns(replay_env, log) / steps)
        mk.append(_run(made, actions, seed)[0] / steps - timer)
    # In place: the same run's own mj_step time, so cache state and trajectory are identical.
    mod = _modules_of(env_id)
    insitu, cost = [], _stopwatch_cost_ns()
    for _ in range(repeats):
        watch, real = _Stopwatch(), mod.mujoco
        mod.mujoco = watch
        try:
            t_step = _run(unwrapped, actions, seed)[0] - timer * steps
        finally:
            mod.mujoco = real
        insitu.append((t_step - watch.ns - cost * watch.calls) / steps)
    raw, mk, phys = np.array(raw), np.array(mk), np.array(phys)
    return {"env": env_id, "unwrapped_sps": 1e9 / np.median(raw), "make_sps": 1e9 / np.median(mk),
            "physics_us": np.median(phys) / 1e3, "overhead_us": np.median(raw - phys) / 1e3,
            "overhead_make_us": np.median(mk - phys) / 1e3, "overhead_insitu_us": np.median(insitu) / 1e3}


def raw_step_rate(model: mujoco.MjModel, n: int = 20000) -> float:
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    t0 = perf()
    mujoco.mj_step(model, d, nstep=n)
    return n / ((perf() - t0) / 1e9)


def sensor_modes(layout: str, moves: int, repeats: int, seed: int = 0) -> dict:
    """µs per Maze-v0 move with the rangefinders computed in every substep (what mj_step does when
    sensors are on: the old env) against once per move for the reported pose (the env now).
    The same seeded moves in both; the env's Python is the same, so the difference is physics."""
    actions = np.random.default_rng(seed).integers(1, 5, size=moves).tolist()

    def run(every_substep: bool) -> float:
        env = gym.make("testbed/Maze-v0", layout=layout).unwrapped
        if every_substep:
            env._flags_off = env._flags_on
            env.model.opt.disableflags = env._flags_on
            env._sense = lambda: None  # the readings mj_step left: those of the last substep's start
        env.reset(seed=seed)
        t0 = perf()
        for a in actions:
            env.step(a)
        return (perf() - t0) / moves / 1e3

    before, after = [], []
    for _ in range(repeats):
        before.append(run(True))
        after.append(run(False))
    return {"before": float(np.median(before)), "after": float(np.median(after))}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--repeats", type=int, default=7)
    args = p.parse_args(argv)

    cases = [("testbed/Maze-v0", {"layout": "old_town"}), ("testbed/Maze-v0", {"layout": "grid3x3"}),
             ("testbed/Cart-v0", {}), ("InvertedPendulum-v5", {})]
    print("raw mj_step (one call, nstep=20000):")
    for env_id, kw in cases:
        try:
            model = gym.make(env_id, **kw).unwrapped.model
        except Exception as exc:  # InvertedPendulum needs gymnasium[mujoco]
            print(f"  {env_id}: skipped ({exc})")
            continue
        print(f"  {env_id:24s} {str(kw):24s} {raw_step_rate(model):12,.0f} steps/s")

    rows = []
    for env_id, kw in cases:
        try:
            rows.append((kw, measure(env_id, kw, args.steps, args.repeats)))
        except Exception as exc:
            print(f"{env_id}: skipped ({exc})", file=sys.stderr)
    print()
    print("| env | kwargs | unwrapped steps/s | gym.make steps/s | physics µs/step | overhead µs/step "
          "(unwrapped) | overhead µs/step (make) | overhead µs/step (in place) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for kw, r in rows:
        print(f"| {r['env']} | {kw} | {r['unwrapped_sps']:,.0f} | {r['make_sps']:,.0f} | {r['physics_us']:.1f} "
              f"| {r['overhead_us']:.2f} | {r['overhead_make_us']:.2f} | {r['overhead_insitu_us']:.2f} |")
    print()
    print("Maze-v0 rangefinders, µs per move (median): computed in every substep by mj_step (before) "
          "against once, for the reported pose (now):")
    for layout in ("old_town", "labyrinth"):
        r = sensor_modes(layout, args.steps // 3, args.repeats)
        print(f"  {layout:10s} before {r['before']:7.1f}   now {r['after']:7.1f}   "
              f"({100 * (1 - r['after'] / r['before']):.1f}% less)")
    ref = next((r for _, r in rows if r["env"] == "InvertedPendulum-v5"), None)
    if ref:
        print()
        for kw, r in rows:
            if r is not ref:
                print(f"{r['env']} {kw}: overhead {r['overhead_us'] / ref['overhead_us']:.2f}x InvertedPendulum-v5's "
                      f"replayed, {r['overhead_insitu_us'] / ref['overhead_insitu_us']:.2f}x in place (target <= 1.5x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
