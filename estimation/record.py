"""Recording estimation runs, and reading them back: the entity paths ``estimation`` owns.

Cart comparisons (:func:`log_comparison`), on the ``step`` and ``sim_time`` timelines:

=================================================  ==================================================
``/estimation/<scenario>/seed<k>/truth``           position and velocity from MuJoCo
``…/measurement``, ``…/control``                   the sensor readings and the known force
``…/<filter>/position``, ``…/velocity``            ``[x − 2σ, x, x + 2σ]``: the estimate and its band
``/particles/<scenario>/seed<k>/<filter>``         the particle cloud in (position, velocity), coloured
                                                   by weight, every ``cloud_every`` steps (first seed)
``/world/bodies/cart``                             the true cart of the first run, over its geometry
``/estimation/summary/<scenario>/<filter>``        ``[pos RMSE, vel RMSE, NEES, NIS, log-lik]`` (step 0)
=================================================  ==================================================

Localisation (:func:`log_localization`): ``/localize/cell`` ``[true, filtered, smoothed,
Viterbi]`` per step, ``/localize/belief/filtered`` and ``smoothed`` images,
``/localize/accuracy`` ``[filtered, smoothed, Viterbi]``.

Identification (:func:`log_identification`): the cart run identified from under
``/estimation/identify`` (as above), the chain as ``/mcmc/damping`` and ``/mcmc/sigma`` on the
``sample`` timeline, the posterior summary and the tuned-against-mistuned comparison.

The ``read_*`` functions read each back from a :class:`sim.recording.Recording`;
:func:`read_cart_run` gives a recorded run as a :class:`~estimation.cart.CartRun`
(``testbed identify --from`` and ``--verify`` use it).
"""

from __future__ import annotations

import numpy as np
import rerun as rr

from sim.recording import Recorder, log_world

from .compare import CompareResult

ESTIMATION, PARTICLES, CART_POSE = "estimation", "particles", "world/bodies/cart"
SUMMARY = f"{ESTIMATION}/summary"
SUMMARY_COLUMNS = ("pos_rmse", "vel_rmse", "nees", "nis", "loglik")
LOCALIZE = "localize"
IDENTIFY = f"{ESTIMATION}/identify"


def _weight_colors(w: np.ndarray) -> np.ndarray:
    r = w / w.max() if w.max() > 0 else w
    rgb = np.stack([255 * r, 80 + 100 * (1 - r), 255 * (1 - r)], axis=1)
    return np.clip(rgb, 0, 255).astype(np.uint8)


def filter_label(name: str, particles: int | None) -> str:
    return name + (f"-{particles}" if particles else "")


def log_cart_run(recorder: Recorder, base: str, run) -> None:
    """Truth, readings and controls of one :class:`~estimation.cart.CartRun` under ``base``."""
    times = {"step": np.arange(len(run.truth)), "sim_time": run.times}
    recorder.columns(f"{base}/truth", run.truth, **times)
    recorder.columns(f"{base}/measurement", run.measurements, **times)
    recorder.columns(f"{base}/control", run.controls, **times)


def log_comparison(recorder: Recorder, result: CompareResult, *, record_seeds: int | None = None) -> list[int]:
    """Every scenario's first ``record_seeds`` seeds (all when None): truth, readings, estimates.
    Returns the seeds recorded."""
    import mujoco

    from .cart import CartProblem
    shown = {}
    for scenario, runs in result.runs.items():
        for run in runs[:record_seeds]:
            shown[scenario, run.seed] = run
            log_cart_run(recorder, f"{ESTIMATION}/{scenario}/seed{run.seed}", run)
    first_seed = {}
    for scenario, seed in shown:
        first_seed.setdefault(scenario, seed)
    if shown:  # the true cart on its rail, for the first run shown
        (scenario, _), run = next(iter(shown.items()))
        model = CartProblem(scenario).model
        log_world(recorder, model, mujoco.MjData(model))
        z0 = float(model.body_pos[model.body("cart").id][2])
        T = len(run.truth)
        recorder.poses(CART_POSE, np.column_stack([run.truth[:, 0], np.zeros(T), np.full(T, z0)]),
                       np.tile([0.0, 0.0, 0.0, 1.0], (T, 1)), step=np.arange(T), sim_time=run.times)
    for tr in result.traces:
        run = shown.get((tr.scenario, tr.seed))
        if run is None:
            continue
        name = filter_label(tr.filter, tr.particles)
        base = f"{ESTIMATION}/{tr.scenario}/seed{tr.seed}/{name}"
        sd = np.sqrt(np.maximum(np.diagonal(tr.P, axis1=1, axis2=2), 0.0))  # (T, 2)
        times = {"step": np.arange(len(tr.x)), "sim_time": run.times}
        for i, label in enumerate(("position", "velocity")):
            band = np.column_stack([tr.x[:, i] - 2 * sd[:, i], tr.x[:, i], tr.x[:, i] + 2 * sd[:, i]])
            recorder.columns(f"{base}/{label}", band, **times)
        if tr.seed == first_seed[tr.scenario]:
            for k, particles, weights in tr.clouds:
                recorder.log(f"{PARTICLES}/{tr.scenario}/seed{tr.seed}/{name}",
                             rr.Points2D(particles.copy(), colors=_weight_colors(weights), radii=0.003),
                             step=k, sim_time=float(run.times[k]))
    for row in result.rows:
        name = filter_label(row["filter"], row["particles"])
        recorder.log(f"{SUMMARY}/{row['scenario']}/{name}", rr.Scalars([row[c] for c in SUMMARY_COLUMNS]), step=0)
    recorder.flush()
    return sorted({seed for _, seed in shown})


def recorded_runs(rec) -> dict[str, list[int]]:
    """``{scenario: [seeds]}`` of the cart runs a recording holds (``identify`` for an identification)."""
    found: dict[str, set[int]] = {}
    prefix = f"/{ESTIMATION}/"
    for entity in rec.entities:
        parts = entity[len(prefix):].split("/") if entity.startswith(prefix) else []
        if len(parts) == 3 and parts[1].startswith("seed") and parts[2] == "truth":
            found.setdefault(parts[0], set()).add(int(parts[1][4:]))
        elif len(parts) == 2 and parts[0] == "identify" and parts[1] == "truth":
            found.setdefault("identify", set())
    return {k: sorted(v) for k, v in sorted(found.items())}


def read_cart_run(rec, scenario: str = "gaussian", seed: int | None = None, *, steps: int | None = None):
    """A recorded cart run as ``(CartProblem, CartRun)``: the readings and controls a filter needs,
    and the recorded truth. ``ValueError`` naming the file when it is not there."""
    import dataclasses

    from .cart import CartProblem, CartRun, get_scenario
    runs = recorded_runs(rec)
    if scenario not in runs or not runs[scenario]:
        raise ValueError(f"{rec.path}: no {scenario}-scenario run recorded (record one with testbed estimate)")
    k = runs[scenario][0] if seed is None else seed
    if k not in runs[scenario]:
        raise ValueError(f"{rec.path}: seed {k} not recorded; the recording has seeds {runs[scenario]}")
    base = f"{ESTIMATION}/{scenario}/seed{k}"
    try:
        _, z = rec.series(f"{base}/measurement")
        _, u = rec.series(f"{base}/control")
        _, truth = rec.series(f"{base}/truth")
    except KeyError as exc:
        raise ValueError(f"{rec.path}: the run lacks {exc.args[0]}") from None
    sc = dataclasses.replace(get_scenario(scenario), steps=len(z))
    problem = CartProblem(sc)
    times = (np.arange(len(z)) + 1) * sc.frame_skip * problem.model.opt.timestep
    run = CartRun(sc, k, truth, u[:, 0], z, times, np.zeros(2), np.diag(np.square(sc.x0_std)),
                  np.random.SeedSequence(k))
    return problem, run


def read_estimates(rec, scenario: str, seed: int) -> dict[str, dict[str, np.ndarray]]:
    """``{filter: {"position": (T, 3), "velocity": (T, 3)}}`` bands ``[x − 2σ, x, x + 2σ]`` of one run."""
    base = f"/{ESTIMATION}/{scenario}/seed{seed}/"
    out: dict[str, dict[str, np.ndarray]] = {}
    for entity in rec.entities:
        if entity.startswith(base):
            rest = entity[len(base):].split("/")
            if len(rest) == 2 and rest[1] in ("position", "velocity"):
                out.setdefault(rest[0], {})[rest[1]] = rec.series(entity)[1]
    return out


def read_summary(rec) -> list[dict]:
    """The comparison's rows as recorded: scenario, filter and :data:`SUMMARY_COLUMNS`."""
    rows = []
    prefix = f"/{SUMMARY}/"
    for entity in rec.entities:
        parts = entity[len(prefix):].split("/") if entity.startswith(prefix) else []
        if len(parts) == 2:
            values = rec.series(entity)[1][-1]
            rows.append({"scenario": parts[0], "filter": parts[1], **dict(zip(SUMMARY_COLUMNS, values.tolist()))})
    return rows


# -- localisation --------------------------------------------------------------------------------
def log_localization(recorder: Recorder, result) -> None:
    """Beliefs, argmax cells and accuracies of a :class:`~estimation.localize.Localization`."""
    from .localize import belief_image
    lay = result.layout
    for k in range(len(result.cells)):
        recorder.log(f"{LOCALIZE}/belief/filtered", rr.Image(belief_image(lay, result.alpha[k], result.cells[k])),
                     step=k)
        recorder.log(f"{LOCALIZE}/belief/smoothed", rr.Image(belief_image(lay, result.gamma[k], result.cells[k])),
                     step=k)
    recorder.columns(f"{LOCALIZE}/cell", np.column_stack([result.cells, result.alpha.argmax(axis=1),
                                                         result.gamma.argmax(axis=1), result.path]),
                     step=np.arange(len(result.cells)))
    recorder.log(f"{LOCALIZE}/accuracy", rr.Scalars(list(result.accuracy().values())), step=len(result.cells) - 1)


def read_localization(rec) -> dict | None:
    """``{"cells": (T, 4) [true, filtered, smoothed, Viterbi], "accuracy": [3]}``; None if absent."""
    if f"/{LOCALIZE}/cell" not in rec.entities:
        return None
    _, cells = rec.series(f"{LOCALIZE}/cell")
    acc = rec.series(f"{LOCALIZE}/accuracy")[1][-1] if f"/{LOCALIZE}/accuracy" in rec.entities else None
    return {"cells": cells.astype(np.int64), "accuracy": acc}


# -- identification ------------------------------------------------------------------------------
def log_identification(recorder: Recorder, run, posterior, comparison: dict) -> None:
    """The run identified from, the MCMC chain, the posterior summary and the KF comparison."""
    log_cart_run(recorder, IDENTIFY, run)
    chain = np.arange(len(posterior.damping))
    recorder.columns("mcmc/damping", posterior.damping, sample=chain)
    recorder.columns("mcmc/sigma", posterior.sigma, sample=chain)
    s = posterior.summary()
    for name in ("damping", "sigma"):
        r = s[name]
        recorder.log(f"{IDENTIFY}/{name}", rr.Scalars([r["mean"], r["lo"], r["hi"], r["true"]]), step=0)
    for label, r in comparison.items():
        recorder.log(f"{IDENTIFY}/kf/{label}", rr.Scalars([r["damping"], r["sigma"], r["pos_rmse"]]), step=0)


def read_identification(rec) -> dict | None:
    """``{"damping": chain, "sigma": chain, "summary": {name: [mean, lo, hi, true]}}``; None if absent."""
    if "/mcmc/damping" not in rec.entities:
        return None
    summary = {name: rec.series(f"{IDENTIFY}/{name}")[1][-1] for name in ("damping", "sigma")
               if f"/{IDENTIFY}/{name}" in rec.entities}
    return {"damping": rec.series("mcmc/damping")[1][:, 0], "sigma": rec.series("mcmc/sigma")[1][:, 0],
            "summary": summary}
