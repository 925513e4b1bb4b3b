"""Sutton & Barto's Mountain Car (Example 10.1, Figures 10.2 and 12.10) with the testbed's tile coder
and linear agents, then tiles against binning on Cart-v0, and the cost per step.

    python bench/tiles.py [--runs 100] [--lambda-runs 30] [--only sarsa,lambda,cart,cost] [--workers 2]
                          [--figure docs/mountain_car.png]

The book's settings: gymnasium's MountainCar-v0 without its 200-step TimeLimit (its dynamics
are the book's: velocity reset at the left bound, start x ~ U[−0.6, −0.4), the goal at
x ≥ 0.5), 8 tilings of 8 × 8 over position × velocity, greedy (ε = 0), weights 0 (optimistic:
every reward is −1), γ = 1. Reported: steps per episode averaged over the first 50 episodes and
over the runs, with 95% CIs; α is given as α × 8 (the book's axis), each weight moving by α/8.
Runs are spread over ``--workers`` processes; each run is seeded by its index.
"""

from __future__ import annotations

import argparse
import math
import time
from concurrent.futures import ProcessPoolExecutor

import _isolate  # noqa: F401
import numpy as np

EPISODES = 50


def _mountain_car():
    import dataclasses

    import gymnasium as gym

    from sim.tiles import tiles_for
    spec = dataclasses.replace(gym.spec("MountainCar-v0"), max_episode_steps=None)
    return tiles_for(gym.make(spec), "tiles:8x8", 8)


def one_run(args) -> np.ndarray:
    """The first 50 episodes' lengths of one run: ``(algorithm, alpha, lam, seed)``."""
    from learning import Greedy, train
    from learning.linear import LinearSARSA, LinearSARSALambda
    algo, alpha, lam, seed = args
    env = _mountain_car()
    n = int(env.observation_space.nvec[0])
    if algo == "sarsa":
        agent = LinearSARSA(n, 3, n_tilings=8, alpha=alpha, gamma=1.0, policy=Greedy(), seed=seed)
    else:
        agent = LinearSARSALambda(n, 3, n_tilings=8, alpha=alpha, gamma=1.0, lam=lam, trace="replacing",
                                  policy=Greedy(), seed=seed)
    return train(env, agent, EPISODES, seed=seed, max_steps=100_000).lengths


def averaged(pool, algo: str, alpha: float, lam: float, runs: int) -> tuple[float, float, np.ndarray]:
    """Steps per episode over the first 50 episodes, its 95% CI over the runs, and the mean curve."""
    lengths = np.array(list(pool.map(one_run, [(algo, alpha, lam, s) for s in range(runs)])))
    per_run = lengths.mean(axis=1)
    return float(per_run.mean()), float(1.96 * per_run.std(ddof=1) / math.sqrt(runs)), lengths.mean(axis=0)


def sarsa_table(pool, runs: int, figure: str | None = None) -> str:
    lines = ["| α × 8 | steps per episode, first 50 episodes (95% CI) |", "|---:|---:|"]
    curves = {}
    for a8 in (0.1, 0.2, 0.5):
        m, ci, curves[f"SARSA, α = {a8}/8"] = averaged(pool, "sarsa", a8, 0.0, runs)
        lines.append(f"| {a8} | {m:.1f} ± {ci:.1f} |")
    if figure:
        _, _, curves["SARSA(λ = 0.92), α = 1.2/8"] = averaged(pool, "lambda", 1.2, 0.92, runs)
        _draw(curves, runs, figure)
    return f"### one-step SARSA, {runs} runs\n\n" + "\n".join(lines)


def _draw(curves: dict, runs: int, path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=120)
    for name, y in curves.items():
        ax.plot(np.arange(1, len(y) + 1), y, label=name)
    ax.set(yscale="log", xlabel="episode", ylabel=f"steps per episode (mean of {runs} runs)",
           title="Mountain Car, 8 tilings of 8 × 8")
    ax.legend(frameon=False)
    fig.tight_layout()
    fig.savefig(path)


def lambda_table(pool, runs: int) -> str:
    lams = (0.0, 0.68, 0.84, 0.92, 0.96, 0.98, 0.99)
    alphas = (0.2, 0.4, 0.8, 1.2, 1.6)
    lines = ["| λ | " + " | ".join(f"α×8 = {a}" for a in alphas) + " |", "|---:|" + "---:|" * len(alphas)]
    for lam in lams:
        cells = []
        for a8 in alphas:
            m, ci, _ = averaged(pool, "lambda", a8, lam, runs)
            cells.append(f"{m:.0f} ± {ci:.0f}")
        lines.append(f"| {lam} | " + " | ".join(cells) + " |")
    return (f"### SARSA(λ), replacing traces, {runs} runs: steps per episode over the first 50 episodes "
            "(95% CI)\n\n" + "\n".join(lines))


#: the rows of the Cart-v0 table: (label, weights, key, against); a key is
#: ``bins:E,V,ERR,VEL[,VIEW]@ALPHA`` (the cart discretiser's error and velocity bins over ±ERR m and
#: ±VEL m/s) or ``tiles:AxB[:VIEW]/N[/H]@ALPHA`` (N tilings, hashed into H indices a force level
#: when given); VIEW is ``relative`` for the velocity relative to the target's (default: the
#: cart's own). ``against`` is the key of the row a row's paired difference is taken against (the
#: best binning of its memory), or None.
CART_KINDS = (
    ("binning 9 × 9 over ±1 m, ±3 m/s (the cart discretiser), α = 0.05", 81 * 5, "bins:9,9,1,3@0.05", None),
    ("tiles 4 × 4, 8 tilings hashed into 81 a level, α = 0.2", 81 * 5, "tiles:4x4/8/81@0.2", "bins:9,9,1,3@0.05"),
    ("binning 24 × 24, α = 0.4", 576 * 5, "bins:24,24,1,3@0.4", None),
    ("tiles 5 × 5, 16 tilings, α = 0.3", 16 * 36 * 5, "tiles:5x5/16@0.3", "bins:24,24,1,3@0.4"),
    ("relative: binning 9 × 9, α = 0.05", 81 * 5, "bins:9,9,1,3,relative@0.05", None),
    ("relative: tiles 3 × 3, 8 tilings hashed into 81 a level, α = 0.3", 81 * 5, "tiles:3x3:relative/8/81@0.3",
     "bins:9,9,1,3,relative@0.05"),
    ("relative: binning 12 × 12, α = 0.1", 144 * 5, "bins:12,12,1,3,relative@0.1", None),
    ("relative: binning 24 × 24, α = 0.3", 576 * 5, "bins:24,24,1,3,relative@0.3", None),
    ("relative: binning 24 × 24, α = 0.4", 576 * 5, "bins:24,24,1,3,relative@0.4", None),
    ("relative: binning 24 × 24, α = 0.5", 576 * 5, "bins:24,24,1,3,relative@0.5", None),
    ("relative: binning 24 × 24, α = 0.35", 576 * 5, "bins:24,24,1,3,relative@0.35", None),
    ("relative: binning 24 × 24, α = 0.45", 576 * 5, "bins:24,24,1,3,relative@0.45", None),
    ("relative: binning 16 × 36, α = 0.4", 576 * 5, "bins:16,36,1,3,relative@0.4", None),
    ("relative: binning 36 × 16, α = 0.4", 576 * 5, "bins:36,16,1,3,relative@0.4", None),
    ("relative: tiles 5 × 5, 16 tilings, α = 0.3", 16 * 36 * 5, "tiles:5x5:relative/16@0.3",
     "bins:24,24,1,3,relative@0.4"),
)


def cart_run(args) -> float:
    """Final return (mean of the last 10% of episodes) of one seed: binning or tiles on Cart-v0."""
    import dataclasses
    import warnings

    import sim.discretize as D
    from learning import train
    from testbed import learn
    key, seed, episodes = args
    spec, alpha = key.split("@")
    cfg = learn.LearnConfig(env="testbed/Cart-v0", episodes=episodes, decay_episodes=episodes * 2 // 3,
                            eval_episodes=1, seed=seed, algorithm=["sarsa"], alpha=float(alpha), gamma=0.95)
    if spec.startswith("tiles"):
        feats, tilings, *hashed = spec.split("/")
        cfg = dataclasses.replace(cfg, features=feats, tilings=int(tilings),
                                  hash_size=int(hashed[0]) if hashed else None)
        with warnings.catch_warnings():  # the hash table fills by design; its collisions are counted
            warnings.simplefilter("ignore")
            env, agent = learn.build(cfg, "sarsa")
            r = train(env, agent, episodes, seed=seed, max_steps=200).returns
    else:
        e, v, er, vr, *view = spec[len("bins:"):].split(",")
        shape = {"error_bins": int(e), "velocity_bins": int(v), "error_range": float(er),
                 "velocity_range": float(vr), "velocity": view[0] if view else "cart"}
        plain = D.cart_discretizer
        D.cart_discretizer = lambda env: plain(env, **shape)  # learn's auto discretiser, reshaped
        try:
            env, agent = learn.build(cfg, "sarsa")
        finally:
            D.cart_discretizer = plain
        r = train(env, agent, episodes, seed=seed, max_steps=200).returns
    return float(r[-max(1, episodes // 10):].mean())


def cart_table(pool, seeds: int, episodes: int) -> str:
    """Each kind on the same seeds (common random numbers), so the difference to the row it is
    compared with (its ``against``) is also given per seed, with its own 95% CI: the paired
    comparison the target asks about."""
    rows = ["| features | weights | final return (last 10% of episodes, 95% CI) | minus its binning, paired (95% CI) |",
            "|---|---:|---:|---:|"]
    vals = {}
    for _, _, key, _ in CART_KINDS:
        vals[key] = np.array(list(pool.map(cart_run, [(key, s, episodes) for s in range(seeds)])))
    for label, weights, key, against in CART_KINDS:
        v = vals[key]
        ci = 1.96 * v.std(ddof=1) / math.sqrt(seeds)
        paired = "—"
        if against is not None:
            d = v - vals[against]
            paired = f"{d.mean():+.2f} ± {1.96 * d.std(ddof=1) / math.sqrt(seeds):.2f}"
        rows.append(f"| {label} | {weights} | {v.mean():.2f} ± {ci:.2f} | {paired} |")
    return f"### Cart-v0, SARSA, {seeds} seeds of {episodes} episodes of 200 steps\n\n" + "\n".join(rows)


def cost() -> str:
    import dataclasses

    import gymnasium as gym

    from learning import SARSA, EpsilonGreedy, train
    from learning.linear import LinearSARSA
    from sim.discretize import box_bins
    spec = dataclasses.replace(gym.spec("MountainCar-v0"), max_episode_steps=None)
    binned = box_bins(gym.make(spec), bins=[8, 8], low=[-1.2, -0.07], high=[0.6, 0.07])
    tab = SARSA(64, 3, alpha=0.1, gamma=1.0, policy=EpsilonGreedy(0.1), seed=0)
    tiled = _mountain_car()
    lin = LinearSARSA(int(tiled.observation_space.nvec[0]), 3, n_tilings=8, alpha=0.5, gamma=1.0,
                      policy=EpsilonGreedy(0.1), seed=0)
    out = {}
    for name, env, agent in (("tabular SARSA on 8 x 8 bins", binned, tab), ("linear SARSA on 8 tilings", tiled, lin)):
        t0 = time.perf_counter()
        r = train(env, agent, 5, seed=0, max_steps=2000)
        out[name] = 1e6 * (time.perf_counter() - t0) / r.steps
    a, b = out.values()
    return ("### cost per step on MountainCar-v0 (features included, same run)\n\n"
            + "\n".join(f"- {k}: {v:.1f} µs" for k, v in out.items()) + f"\n- ratio: {b / a:.2f}×")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=100)
    p.add_argument("--lambda-runs", type=int, default=30)
    p.add_argument("--cart-seeds", type=int, default=20)
    p.add_argument("--cart-episodes", type=int, default=1000)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--only", default="cost,sarsa,cart,lambda")
    p.add_argument("--figure", help="sarsa: also draw the mean curves (and SARSA(λ = 0.92)'s) to this PNG")
    args = p.parse_args()
    only = args.only.split(",")
    with ProcessPoolExecutor(args.workers) as pool:
        for part in only:
            t0 = time.perf_counter()
            if part == "cost":
                text = cost()
            elif part == "sarsa":
                text = sarsa_table(pool, args.runs, args.figure)
            elif part == "lambda":
                text = lambda_table(pool, args.lambda_runs)
            else:
                text = cart_table(pool, args.cart_seeds, args.cart_episodes)
            print(text, f"\n\n({time.perf_counter() - t0:.0f} s)\n", flush=True)


if __name__ == "__main__":
    main()
