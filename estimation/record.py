"""Recording estimator comparisons with :class:`sim.recording.Recorder`.

For each scenario and each of the first ``max_runs`` seeds it logs, on the ``step``
and ``sim_time`` timelines:

- ``/estimation/<scenario>/seed<k>/truth`` — position and velocity from MuJoCo;
- ``…/measurement`` and ``…/control`` — the sensor readings and the known force (enough to
  re-identify the cart from the file: ``testbed identify --from FILE``);
- ``…/<filter>/position`` and ``…/velocity`` — ``[x − 2σ, x, x + 2σ]``: the estimate and its band;
- ``/particles/<scenario>/seed<k>`` — the particle cloud in the (position, velocity) plane,
  coloured by weight, every ``cloud_every`` steps;
- ``/world/bodies/cart`` — the true cart moving on its rail (first scenario, first seed),
  over the cart's static geometry;
- ``/estimation/summary/...`` — each row's RMSE, and the whole table as a text document.
"""

from __future__ import annotations

import numpy as np
import rerun as rr

from sim.recording import Recorder, log_world

from .compare import CompareResult, markdown_table


def _weight_colors(w: np.ndarray) -> np.ndarray:
    r = w / w.max() if w.max() > 0 else w
    rgb = np.stack([255 * r, 80 + 100 * (1 - r), 255 * (1 - r)], axis=1)
    return np.clip(rgb, 0, 255).astype(np.uint8)


def log_comparison(recorder: Recorder, result: CompareResult, *, max_runs: int = 2) -> None:
    import mujoco

    from .cart import CartProblem
    recorder.static("meta/table", rr.TextDocument(markdown_table(result.rows), media_type=rr.MediaType.MARKDOWN))
    shown = {}  # (scenario, seed) -> run, for the first max_runs seeds of each scenario
    for scenario, runs in result.runs.items():
        for run in runs[:max_runs]:
            shown[scenario, run.seed] = run
            base = f"estimation/{scenario}/seed{run.seed}"
            times = {"step": np.arange(len(run.truth)), "sim_time": run.times}
            recorder.columns(f"{base}/truth", run.truth, **times)
            recorder.columns(f"{base}/measurement", run.measurements, **times)
            recorder.columns(f"{base}/control", run.controls, **times)
    if shown:  # the true cart on its rail, for the first run shown
        (scenario, _), run = next(iter(shown.items()))
        model = CartProblem(scenario).model
        log_world(recorder, model, mujoco.MjData(model))
        z0 = float(model.body_pos[model.body("cart").id][2])
        T = len(run.truth)
        recorder.poses("world/bodies/cart", np.column_stack([run.truth[:, 0], np.zeros(T), np.full(T, z0)]),
                       np.tile([0.0, 0.0, 0.0, 1.0], (T, 1)), step=np.arange(T), sim_time=run.times)
    for tr in result.traces:
        run = shown.get((tr.scenario, tr.seed))
        if run is None:
            continue
        name = tr.filter + (f"-{tr.particles}" if tr.particles else "")
        base = f"estimation/{tr.scenario}/seed{tr.seed}/{name}"
        sd = np.sqrt(np.maximum(np.diagonal(tr.P, axis1=1, axis2=2), 0.0))  # (T, 2)
        times = {"step": np.arange(len(tr.x)), "sim_time": run.times}
        for i, label in enumerate(("position", "velocity")):
            band = np.column_stack([tr.x[:, i] - 2 * sd[:, i], tr.x[:, i], tr.x[:, i] + 2 * sd[:, i]])
            recorder.columns(f"{base}/{label}", band, **times)
        for k, particles, weights in tr.clouds:
            recorder.log(f"particles/{tr.scenario}/seed{tr.seed}/{name}",
                         rr.Points2D(particles.copy(), colors=_weight_colors(weights), radii=0.003),
                         step=k, sim_time=float(run.times[k]))
    for row in result.rows:
        name = row["filter"] + (f"-{row['particles']}" if row["particles"] else "")
        recorder.log(f"estimation/summary/{row['scenario']}/{name}/pos_rmse", rr.Scalars(row["pos_rmse"]), step=0)
    recorder.flush()


def verify_comparison(recording) -> tuple[bool, str]:
    """Re-simulate the recorded scenarios (truth from MuJoCo, readings from the seeded sensors)
    and compare them with the recording bit for bit. ``recording`` is a ``sim.recording.Recording``."""
    import dataclasses

    from .cart import CartProblem, get_scenario
    config = recording.metadata.get("config", {})
    prefix = "/estimation/"
    found: dict[str, set[int]] = {}
    for entity in recording.entities:
        parts = entity[len(prefix):].split("/") if entity.startswith(prefix) else []
        if len(parts) >= 3 and parts[1].startswith("seed") and parts[2] == "truth":
            found.setdefault(parts[0], set()).add(int(parts[1][4:]))
    if not found:
        return False, "the recording holds no estimator runs to verify"
    checked = 0
    for scenario, seeds in sorted(found.items()):
        sc = get_scenario(scenario)
        if config.get("steps"):
            sc = dataclasses.replace(sc, steps=int(config["steps"]))
        runs = CartProblem(sc).simulate(sorted(seeds))
        for run in runs:
            base = f"{prefix}{scenario}/seed{run.seed}"
            for name, values in (("truth", run.truth), ("measurement", run.measurements)):
                _, recorded = recording.series(f"{base}/{name}")
                if recorded.shape != values.shape or recorded.tobytes() != values.tobytes():
                    return False, f"{base}/{name} differs from the re-simulated run"
            checked += 1
    return True, f"truth and readings match bit for bit in {checked} re-simulated runs"
