"""``testbed plot``: a PNG of what a run is about, drawn from its recording alone.

- learn: the training return per episode (a rolling mean; with several recordings, their
  mean and 95% band across them), and each recording's greedy success rate;
- estimate: each scenario's position error over time per filter with its ±2σ band (the
  first recorded seed);
- localize: each method's position error along the first recorded walk, and MCL's cloud at four moves;
- identify: the MCMC chains of damping and σ.

matplotlib is the ``plot`` extra (``pip install ".[plot]"``), drawn with the Agg backend:
no screen needed.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from estimation.record import (read_cloud, read_control, read_estimates, read_identification, read_localization,
                               read_map, recorded_runs)
from learning.record import read_learning, read_navigation


def _pyplot():
    try:
        import matplotlib
    except ImportError:
        raise RuntimeError("testbed plot needs matplotlib: pip install \".[plot]\"") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def rolling(x: np.ndarray, window: int) -> np.ndarray:
    """Mean of the last ``window`` values at each point (fewer at the start)."""
    c = np.cumsum(np.insert(np.asarray(x, dtype=float), 0, 0.0))
    n = np.arange(1, len(x) + 1)
    lo = np.maximum(n - window, 0)
    return (c[n] - c[lo]) / (n - lo)


def _learn(plt, recs, window: int):
    logs = [(r, read_learning(r)) for r in recs]
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4), gridspec_kw={"width_ratios": [3, 1]})
    curves = [rolling(log.returns, window) for _, log in logs]
    n = min(len(c) for c in curves)
    if len(curves) > 1:
        R = np.stack([c[:n] for c in curves])
        mean, half = R.mean(axis=0), 1.96 * R.std(axis=0, ddof=1) / math.sqrt(len(R))
        ax.plot(mean, color="C0", label=f"mean of {len(R)} runs")
        ax.fill_between(np.arange(n), mean - half, mean + half, color="C0", alpha=0.25, label="95% band")
    else:
        ax.plot(logs[0][1].returns, color="C0", alpha=0.25, label="per episode")
        ax.plot(curves[0], color="C0", label=f"rolling mean ({window})")
    ax.legend()
    algos = [(r.metadata.get("config", {}).get("algorithm") or ["?"])[0] for r, _ in logs]
    same = len(set(algos)) == 1
    names = [f"{'' if same else a + chr(10)}seed {r.metadata.get('seed')}" for a, (r, _) in zip(algos, logs)]
    ax.set(xlabel="training episode", ylabel="return", title="learning curve" + (f": {algos[0]}" if same else ""))
    rates = [100 * log.eval_success.mean() if len(log.eval_success) else 0.0 for _, log in logs]
    ax2.bar(range(len(rates)), rates, color="C2")
    ax2.set_xticks(range(len(rates)), names, fontsize=7, rotation=0 if len(rates) < 6 else 90)
    ax2.set(ylim=(0, 105), ylabel="greedy success %", title="evaluation")
    return fig


def _estimate(plt, rec):
    runs = {s: seeds for s, seeds in recorded_runs(rec).items() if s != "identify"}
    fig, axes = plt.subplots(len(runs), 1, figsize=(10, 2.6 * len(runs)), squeeze=False, sharex=True)
    for ax, (scenario, seeds) in zip(axes[:, 0], runs.items()):
        seed = seeds[0]
        _, truth = rec.series(f"estimation/{scenario}/seed{seed}/truth")
        for j, (name, bands) in enumerate(sorted(read_estimates(rec, scenario, seed).items())):
            b = bands["position"]
            err = b[:, 1] - truth[:, 0]
            ax.plot(err, color=f"C{j}", label=name)
            ax.fill_between(np.arange(len(err)), b[:, 0] - truth[:, 0], b[:, 2] - truth[:, 0], color=f"C{j}",
                            alpha=0.15)
            if "smoothed" in bands:
                ax.plot(bands["smoothed"][:, 0] - truth[:, 0], color=f"C{j}", ls="--", lw=1.0,
                        label=f"{name}, smoothed")
        ax.axhline(0, color="k", lw=0.5)
        ax.set(ylabel="position error (m)", title=f"{scenario}, seed {seed}: estimate − truth, ±2σ")
        ax.legend(fontsize=7, ncol=4)
    axes[-1, 0].set_xlabel("step")
    return fig


def _localize(plt, rec):
    loc = read_localization(rec)
    seed, run = next(iter(loc["seeds"].items()))
    truth = run["truth"]
    has_cloud = f"/localize/{seed}/mcl/particles" in rec.entities
    fig = plt.figure(figsize=(12, 4.2))
    grid = fig.add_gridspec(2, 4) if has_cloud else fig.add_gridspec(1, 1)
    ax = fig.add_subplot(grid[:, :2] if has_cloud else grid[0, 0])
    for method, poses in run["poses"].items():
        ax.plot(np.hypot(*(poses[:, :2] - truth[:, :2]).T), label=method, lw=1.2)
    ax.axhline(0.5, color="k", ls="--", lw=0.7, label="half a cell")
    ax.set(xlabel="move", ylabel="position error (m)", ylim=(0, min(3.0, ax.get_ylim()[1])),
           title=f"seed {seed}: distance from the truth")
    ax.legend(fontsize=8)
    if has_cloud:
        occupied, cell = read_map(rec)
        rows, cols = occupied.shape
        T = len(truth)
        for k, step in enumerate(sorted({0, 1, min(2, T - 1), min(5, T - 1)})):
            a = fig.add_subplot(grid[k // 2, 2 + k % 2])
            poses, weights = read_cloud(rec, seed, step)
            a.imshow(occupied, cmap="Greys", vmin=0, vmax=1.6, extent=(0, cols * cell, 0, rows * cell))
            order = np.argsort(weights)
            shade = 0.45 + 0.55 * weights[order] / max(weights.max(), 1e-300)
            a.scatter(poses[order, 0], poses[order, 1], s=2, color=plt.cm.Reds(shade), lw=0)
            a.plot(*truth[step, :2], "o", mfc="none", mec="limegreen", ms=9, mew=1.5)
            a.set(title=f"move {step}: {len(poses):,} particles", xticks=[], yticks=[], aspect="equal")
    fig.suptitle(f"maze localisation ({rec.metadata.get('config', {}).get('layout', '')})", fontsize=10)
    return fig


def _control(plt, rec):
    """Per scenario, the first recorded seed: the reference and the true position under each
    estimator (left), the force (right)."""
    ctl = read_control(rec)
    scenarios = sorted({sc for sc, _, _ in ctl["runs"]})
    fig, axes = plt.subplots(len(scenarios), 2, figsize=(12, 2.8 * len(scenarios)), squeeze=False)
    for row, sc in zip(axes, scenarios):
        seed = min(s for c, s, _ in ctl["runs"] if c == sc)
        runs = {e: v for (c, s, e), v in ctl["runs"].items() if c == sc and s == seed}
        ref = next(iter(runs.values()))["reference"][:, 0]
        row[0].plot(ref, "k--", lw=1, label="reference")
        for j, (e, v) in enumerate(sorted(runs.items())):
            row[0].plot(v["truth"][:, 0], color=f"C{j}", lw=1, label=f"cart on {e}")
            row[1].plot(v["force"][:, 0], color=f"C{j}", lw=0.8, label=e)
        row[0].set(ylabel="position (m)", title=f"{sc}, seed {seed}: tracking")
        row[1].set(ylabel="force (N)", title="the controller's force")
        row[0].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("step")
    fig.suptitle("closed-loop control of the cart on each estimate", fontsize=10)
    return fig


def _navigate(plt, rec):
    """Success and steps to the goal per policy (from the table kept in the recording), and one
    seed's belief over the maze at a few steps, for the dual policy (else the first recorded)."""
    from sim.layouts import load_layout
    from sim.maze_model import belief_image
    from .navigate import DETERMINISTIC
    nav = read_navigation(rec)
    summary = nav["summary"]
    names = list(summary)
    fig = plt.figure(figsize=(12, 5.5))
    grid = fig.add_gridspec(2, 5)
    ax = fig.add_subplot(grid[0, :2])
    ok = [100 * summary[n][DETERMINISTIC.index("success")] for n in names]
    ax.bar(range(len(names)), ok, color="C2")
    ax.set_xticks(range(len(names)), names, fontsize=8, rotation=30)
    ax.set(ylim=(0, 105), ylabel="reached the goal %", title="success")
    ax = fig.add_subplot(grid[1, :2])
    med = [summary[n][DETERMINISTIC.index("steps_median")] for n in names]
    mean = [summary[n][DETERMINISTIC.index("steps_mean")] for n in names]
    ci = [summary[n][DETERMINISTIC.index("steps_ci")] for n in names]
    x = np.arange(len(names))
    ax.bar(x - 0.2, med, 0.4, label="median", color="C0")
    ax.bar(x + 0.2, mean, 0.4, yerr=np.nan_to_num(ci), label="mean, 95% CI", color="C1")
    ax.set_xticks(x, names, fontsize=8, rotation=30)
    ax.set(ylabel="moves to the goal", title="steps (runs that reached it)")
    ax.legend(fontsize=7)
    if nav["runs"]:
        seed, runs = next(iter(nav["runs"].items()))
        policy = "dual" if "dual" in runs else next(iter(runs))
        beliefs = runs[policy].get("beliefs")
        lay = load_layout(rec.metadata.get("config", {}).get("layout", "labyrinth"))
        if beliefs is not None and beliefs.shape[1] == lay.n_free:
            T = len(beliefs)
            steps = sorted({0, 1, min(3, T - 1), min(8, T - 1), min(15, T - 1), T - 1})[:6]
            for k, step in enumerate(steps):
                a = fig.add_subplot(grid[k // 3, 2 + k % 3])
                a.imshow(belief_image(lay, beliefs[step]))
                a.set(title=f"{policy}, seed {seed}: move {step}", xticks=[], yticks=[])
    fig.suptitle(f"navigation on the belief ({rec.metadata.get('config', {}).get('layout', '')})", fontsize=10)
    return fig


def _identify(plt, rec):
    ident = read_identification(rec)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    for ax, name in zip(axes, ("damping", "sigma")):
        ax.plot(ident[name], lw=0.6)
        if name in ident["summary"]:
            ax.axhline(ident["summary"][name][3], color="k", ls="--", label="true")
            ax.legend()
        ax.set(xlabel="sample", title=f"{name} chain")
    return fig


def _sweep(plt, rec, window: int):
    from .sweep import read_summary_curves
    curves = read_summary_curves(rec)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for label, band in curves.items():
        w = max(1, min(window, len(band) // 5))
        band = np.column_stack([np.convolve(band[:, j], np.ones(w) / w, mode="valid") for j in range(3)])
        x = np.arange(len(band)) + w - 1
        line, = ax.plot(x, band[:, 1], lw=1.2, label=label)
        ax.fill_between(x, band[:, 0], band[:, 2], color=line.get_color(), alpha=0.2, lw=0)
    ax.set(xlabel="episode", ylabel="training return (rolling mean; 95% band over seeds)",
           title=f"sweep: {rec.metadata.get('experiment', '')}, {len(curves)} groups")
    ax.legend(fontsize=7)
    return fig


def _sweep_bars(plt, rec):
    """A sweep without curves (estimate, localize, identify): its ranking metric per group, ± 95% CI."""
    from .sweep import METRICS, read_summary_metrics
    groups = read_summary_metrics(rec)
    if not groups:
        raise ValueError(f"{rec.path}: a sweep summary with no groups")
    experiment = rec.metadata.get("experiment", "")
    names = next(iter(groups.values()))
    wanted = METRICS.get(experiment, [(next(iter(names)), None)])[0][0]
    metric = next((m for m in names if m == wanted or m.endswith("." + wanted)), next(iter(names)))
    labels = list(groups)
    means = [groups[g].get(metric, (np.nan, np.nan))[0] for g in labels]
    cis = [groups[g].get(metric, (np.nan, np.nan))[1] for g in labels]
    fig, ax = plt.subplots(figsize=(8, 0.5 * len(labels) + 1.5))
    y = np.arange(len(labels))[::-1]
    ax.barh(y, means, xerr=np.nan_to_num(cis), color="C0", alpha=0.7)
    ax.set_yticks(y, labels, fontsize=7)
    ax.set(xlabel=f"{metric} (mean, 95% CI over seeds)", title=f"sweep: {experiment}, best first")
    return fig


def plot(recs: list, out: Path, *, window: int = 20) -> Path:
    """Draw ``recs`` (recordings of one kind) to ``out`` (PNG)."""
    plt = _pyplot()
    kinds = {r.metadata.get("kind") for r in recs}
    if len(kinds) > 1:
        raise ValueError(f"plot recordings of one kind at a time, got {', '.join(map(str, sorted(kinds, key=str)))}")
    kind = kinds.pop()
    if kind == "learn" and all(read_learning(r) is not None for r in recs):
        fig = _learn(plt, recs, window)
    elif len(recs) > 1:
        raise ValueError(f"several recordings make one plot for learn runs only; this is {kind}")
    elif kind == "estimate" and recorded_runs(recs[0]):
        fig = _estimate(plt, recs[0])
    elif kind == "localize" and read_localization(recs[0]) is not None:
        fig = _localize(plt, recs[0])
    elif kind == "sweep":
        from .sweep import read_summary_curves
        fig = _sweep(plt, recs[0], window) if read_summary_curves(recs[0]) else _sweep_bars(plt, recs[0])
    elif kind == "control" and read_control(recs[0]) is not None:
        fig = _control(plt, recs[0])
    elif kind == "navigate" and read_navigation(recs[0]) is not None:
        fig = _navigate(plt, recs[0])
    elif kind == "identify" and read_identification(recs[0]) is not None:
        fig = _identify(plt, recs[0])
    else:
        raise ValueError(f"{recs[0].path}: nothing to plot (kind {kind!r}, or the run ended before recording it)")
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
