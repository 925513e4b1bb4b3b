"""estimation's maze localisation, cart comparison, recordings and maze comparison by hand: the
results' numbers worked out from their definitions, boundaries and exact messages
(tests/MUTANTS.md: the mutants these kill)."""

import math
import re
import threading
import warnings

import numpy as np
import pytest

import sim  # noqa: F401
from estimation.hmm import forward, forward_backward, viterbi
from estimation.maze.localize import Localization, localize
from sim.layouts import parse_layout
from sim.maze_model import sensor_matrix, transition_matrix, wall_symbol

# -- estimation/maze/localize.py -------------------------------------------------------------

#: 3×3 with a centre wall, 2 m cells: a reading of 1.4 m is a wall (< 0.75 · 2), 1.6 m is open;
#: with the default 1 m cell both would be open
GRID = parse_layout("S..\n.#.\n..G", name="g", cell_size=2.0)


class ScriptedMaze:
    """Maze-v0's interface without MuJoCo: moves exactly as commanded (no slip), yaw 0, and ranges
    (E, N, W, S at yaw 0) that say the cell's walls. Each step advances ``clock`` by 0.1 s."""

    def __init__(self, lay):
        self.lay, self.cell, self.resets, self.clock = lay, None, [], 0.0

    def _obs(self):
        sym = wall_symbol(self.lay, self.cell)  # bits N, E, S, W
        wall = [bool(sym >> i & 1) for i in range(4)]
        ranges = [1.4 if w else 1.6 for w in (wall[1], wall[0], wall[3], wall[2])]
        return np.array([0.0, 0.0, 0.0, 0.0, 0.0, *ranges])

    def reset(self, *, seed, options):
        self.resets.append((seed, options))
        self.cell = tuple(options["start"])
        return self._obs(), {"cell": self.cell}

    def step(self, a):
        self.clock += 0.1
        self.cell = self.lay.step(self.cell, a)
        return self._obs(), -1.0, False, False, {"cell": self.cell}


def hand_walk(lay, steps, seed, flip):
    """localize's draws replayed from the same seed: start, actions, then the bit flips."""
    rng = np.random.default_rng(seed)
    cell = lay.free_cells[int(rng.integers(lay.n_free))]
    start, cells, actions = cell, [cell], []
    for _ in range(steps):
        a = int(rng.integers(1, 5))
        cell = lay.step(cell, a)
        actions.append(a)
        cells.append(cell)
    flips = rng.random((steps + 1, 4)) < flip
    symbols = np.array([wall_symbol(lay, c) for c in cells]) ^ (flips @ np.array([1, 2, 4, 8]))
    return start, [lay.cell_index(c) for c in cells], actions, symbols


def test_localize_on_a_scripted_walk_is_the_hmm_of_its_draws():
    env = ScriptedMaze(GRID)
    r = localize(GRID, slip=0.2, flip=0.1, steps=12, seed=3, env=env)
    start, cells, actions, symbols = hand_walk(GRID, 12, 3, 0.1)
    assert env.resets == [(3, {"start": start})]
    assert r.layout is GRID and r.cells.tolist() == cells and r.actions.tolist() == actions
    assert r.symbols.tolist() == symbols.tolist()
    assert sorted(set(actions)) == [1, 2, 3, 4] and len(set(cells)) > 3  # every move drawn, a real walk
    true = [wall_symbol(GRID, GRID.free_cells[c]) for c in cells]
    assert 0 < np.count_nonzero(symbols != np.array(true)) < 13  # some readings flipped, not all
    # the HMM by hand: uniform prior over the 8 cells, one transition matrix per commanded move
    pi = np.full(8, 1 / 8)
    A = np.stack([transition_matrix(GRID, a, 0.2) for a in actions])
    B = sensor_matrix(GRID, 0.1)
    alpha, ll = forward(pi, A, B, symbols)
    np.testing.assert_array_equal(r.alpha, alpha)
    assert r.loglik == ll
    np.testing.assert_array_equal(r.gamma, forward_backward(pi, A, B, symbols)[0])
    np.testing.assert_array_equal(r.path, viterbi(pi, A, B, symbols)[0])


def test_localize_without_flips_reads_the_walls_and_one_step_is_enough():
    env = ScriptedMaze(GRID)
    r = localize(GRID, slip=0.0, flip=0.0, steps=1, seed=5, env=env)
    start, cells, actions, _ = hand_walk(GRID, 1, 5, 0.0)
    assert r.cells.tolist() == cells and r.actions.tolist() == actions and r.alpha.shape == (2, 8)
    assert r.symbols.tolist() == [wall_symbol(GRID, GRID.free_cells[c]) for c in cells]
    with pytest.raises(ValueError, match=re.escape("steps must be >= 1, got 0")):
        localize(GRID, slip=0.0, flip=0.0, steps=0, seed=5, env=env)


def test_localize_builds_maze_v0_with_the_layout_and_slip(monkeypatch):
    # no env given: Maze-v0 is made with the walk's layout and slip
    made = []

    def make(*args, **kwargs):
        made.append((args, kwargs))
        return ScriptedMaze(kwargs["layout"])

    monkeypatch.setattr("gymnasium.make", make)
    r = localize(GRID, slip=0.2, flip=0.0, steps=3, seed=0)
    assert made == [(("testbed/Maze-v0",), {"layout": GRID, "slip": 0.2})]
    assert r.cells.tolist() == hand_walk(GRID, 3, 0, 0.0)[1]


def test_localize_progress_bar(capsys, monkeypatch):
    env = ScriptedMaze(GRID)
    localize(GRID, slip=0.2, flip=0.1, steps=30, seed=3, env=env)
    assert capsys.readouterr().err == ""
    # tqdm's clock is the walk's (0.1 s a move), no monitor thread, a lock of its own
    monkeypatch.setattr("tqdm.std.time", lambda: env.clock)
    monkeypatch.setattr("tqdm.std.tqdm.monitor_interval", 0)
    monkeypatch.setattr("tqdm.std.tqdm._lock", threading.RLock(), raising=False)
    localize(GRID, slip=0.2, flip=0.1, steps=30, seed=3, env=env, progress=True)
    err = capsys.readouterr().err
    assert "move/s]" in err and not err.endswith("\n")  # counted in moves; cleared at the end
    drawn = [int(n) for n in re.findall(r"(\d+)/30 ", err)]
    assert drawn[0] == 0 and drawn[-1] >= 25 and set(np.diff(drawn)) <= {5, 6}  # every half second of the walk


def toy(cells, alpha_top, gamma_top, path):
    """A Localization whose beliefs put their mass on the given cells."""
    T, K = len(cells), 4
    alpha, gamma = np.full((T, K), 0.1), np.full((T, K), 0.1)
    alpha[np.arange(T), alpha_top] = 0.7
    gamma[np.arange(T), gamma_top] = 0.7
    return Localization(GRID, np.array(cells), np.zeros(T, int), np.ones(T - 1, int), alpha, gamma,
                        np.array(path), -3.0)


def test_accuracy_and_its_skip_boundaries():
    r = toy([0, 1, 2, 3], [0, 1, 0, 3], [0, 0, 2, 3], [1, 1, 2, 3])
    assert r.accuracy() == {"forward (filtering)": 0.75, "forward-backward (smoothing)": 0.75,
                            "viterbi (most likely path)": 0.75}
    # after the first: filter 1, 0, 3 vs 1, 2, 3 → 2/3; smoother 0, 2, 3 → 2/3; Viterbi 1, 2, 3 → 1
    assert r.accuracy(1) == {"forward (filtering)": 2 / 3, "forward-backward (smoothing)": 2 / 3,
                             "viterbi (most likely path)": 1.0}
    assert r.accuracy(3) == {"forward (filtering)": 1.0, "forward-backward (smoothing)": 1.0,
                             "viterbi (most likely path)": 1.0}  # the last step alone
    for bad in (4, -1):
        with pytest.raises(ValueError, match=re.escape(
                f"skip must be in [0, 3] for a walk of 4 cells, got {bad}")):
            r.accuracy(bad)


def test_table_caps_the_skip_at_half_the_walk():
    r = toy([0, 1, 2, 3, 0, 1], [0, 1, 0, 3, 0, 2], [0, 0, 2, 3, 0, 1], [1, 1, 2, 3, 0, 1])
    # skip 10 → 6 // 2 = 3; filter 4/6 = 67%, then 0, 2 vs 0, 1 (and 3 right) → 2/3; smoother 5/6, 3/3
    assert r.table() == "\n".join([
        "| method | accuracy, all 6 steps | after the first 3 |", "|---|---:|---:|",
        "| forward (filtering) | 67% | 67% |",
        "| forward-backward (smoothing) | 83% | 100% |",
        "| viterbi (most likely path) | 83% | 100% |"])
    assert r.table(skip=1).splitlines()[0] == "| method | accuracy, all 6 steps | after the first 1 |"
    assert r.table(skip=1).splitlines()[2] == "| forward (filtering) | 67% | 60% |"  # 3 of 5
    long = toy([0] * 24, [0] * 24, [0] * 24, [0] * 24)  # 24 // 2 = 12 > 10: the default skip itself
    assert long.table().splitlines()[0] == "| method | accuracy, all 24 steps | after the first 10 |"


# -- estimation/cart/compare.py --------------------------------------------------------------
def cart_case(name="gaussian", steps=12, seeds=(2,)):
    """A short scenario and its runs (function-scoped: each test calls the code under test itself)."""
    import dataclasses

    from estimation.cart import CartProblem, get_scenario
    problem = CartProblem(dataclasses.replace(get_scenario(name), steps=steps))
    return problem, problem.simulate(list(seeds))


def by_hand(f, run):
    """The Filter protocol stepped by hand: estimates, covariances, NIS and log-likelihoods."""
    from estimation.filters import innovation_stats
    T = len(run.truth)
    xs, Ps, nis, ll = np.zeros((T, 2)), np.zeros((T, 2, 2)), np.full(T, np.nan), np.zeros(T)
    for k in range(T):
        f.predict(run.controls[k])
        z = run.measurements[k]
        f.update(None if np.isnan(z).any() else z)
        xs[k], Ps[k], ll[k] = f.x, f.P, f.log_likelihood
        if f.y is not None:
            nis[k] = innovation_stats(f.y, f.S)[1]
    return xs, Ps, nis, ll


def test_run_filter_is_the_filter_stepped_by_hand_with_its_rmse_and_nees():
    from estimation.cart.compare import make_filter, run_filter
    problem, (run,) = cart_case()
    run.measurements[3] = np.nan  # a missing reading: update(None), no NIS that step
    tr = run_filter("kf", problem, run)
    xs, Ps, nis, ll = by_hand(make_filter("kf", problem, run), run)
    np.testing.assert_array_equal(tr.x, xs)
    np.testing.assert_array_equal(tr.P, Ps)
    np.testing.assert_array_equal(tr.nis, nis)
    np.testing.assert_array_equal(tr.loglik, ll)
    assert np.isnan(tr.nis[3]) and np.isfinite(np.delete(tr.nis, 3)).all()
    e = xs - run.truth
    nees = [ek @ np.linalg.inv(Pk) @ ek for ek, Pk in zip(e, Ps, strict=True)]
    np.testing.assert_allclose(tr.nees, nees, rtol=1e-12)
    # RMSE = √(mean e²) per component
    assert tr.pos_rmse == pytest.approx(np.sqrt(np.mean(e[:, 0] ** 2)), rel=1e-12)
    assert tr.vel_rmse == pytest.approx(np.sqrt(np.mean(e[:, 1] ** 2)), rel=1e-12)
    assert (tr.scenario, tr.filter, tr.particles, tr.seed) == ("gaussian", "KF", None, 2)
    assert tr.seconds > 0 and tr.clouds == [] and tr.smoothed is None and np.isnan(tr.smoothed_rmse)


def test_run_filter_particle_seeded_from_the_run_with_clouds_and_steps():
    from estimation.cart.compare import make_filter, run_filter
    problem, (run,) = cart_case()
    seen = []
    tr = run_filter("apf", problem, run, 30, keep_clouds=5, on_step=lambda k, f: seen.append((k, f.name)))
    xs = by_hand(make_filter("apf", problem, run, 30), run)[0]  # seeded from run.filter_seed both times
    np.testing.assert_array_equal(tr.x, xs)
    assert (tr.filter, tr.particles) == ("APF", 30) and seen == [(k, "APF") for k in range(12)]
    assert [c[0] for c in tr.clouds] == [0, 5, 10]  # every 5th step from 0
    assert all(p.shape == (30, 2) and w.shape == (30,) for _, p, w in tr.clouds)
    # a kept cloud is a copy: later steps do not move it
    assert not np.array_equal(tr.clouds[0][1], tr.clouds[1][1])
    other = run_filter("pf", problem, run, 30, seed=np.random.default_rng(5))
    assert other.filter == "PF" and not np.array_equal(other.x, tr.x)
    assert run_filter("kf", problem, run, keep_clouds=5).clouds == []  # no cloud for a KF
    assert run_filter("pf", problem, run, 30, keep_clouds=5, on_step=None).clouds[1][0] == 5


def test_run_filter_smoothing_rts_ffbs_and_none():
    from estimation.cart.compare import SMOOTHING_JITTER, run_filter
    from estimation.smoothing import History, ffbs_mcmc, gaussian_transition, rts
    problem, (run,) = cart_case()
    kf = run_filter("kf", problem, run, smoothing=True)
    lin = problem.assumed
    want = rts(kf.x, kf.P, lin.F, problem.Q, lin.G, run.controls)[0]
    np.testing.assert_array_equal(kf.smoothed, want)
    assert kf.smoothed_rmse == pytest.approx(np.sqrt(np.mean((want[:, 0] - run.truth[:, 0]) ** 2)), rel=1e-12)
    pf = run_filter("pf", problem, run, 25, smoothing=True)
    hist = History()
    run_filter("pf", problem, run, 25, on_step=hist)
    log_f = gaussian_transition(lin.F, lin.G, problem.Q + SMOOTHING_JITTER, run.controls)
    rng = np.random.default_rng(np.random.SeedSequence(run.seed, spawn_key=(7,)))
    np.testing.assert_allclose(pf.smoothed, ffbs_mcmc(hist, log_f, 25, rng).mean(axis=1), rtol=1e-12)
    assert SMOOTHING_JITTER.tolist() == [[1e-6, 0.0], [0.0, 1e-6]]  # 1 mm, 1 mm/s
    ukf = run_filter("ukf", problem, run, smoothing=True)
    assert ukf.smoothed is None and np.isnan(ukf.smoothed_rmse)


def test_run_filter_and_make_filter_refusals():
    from estimation.cart.compare import CloudKeeper, filter_for, make_filter, run_filter
    problem, (run,) = cart_case()
    with pytest.raises(ValueError, match=re.escape(
            "filter must be one of ['kf', 'ekf', 'ukf', 'pf', 'apf'], got 'lqg'")):
        make_filter("lqg", problem, run)
    assert filter_for("ekf", problem, run.x0_mean, run.P0).name == "EKF"
    import dataclasses
    empty = dataclasses.replace(run, truth=run.truth[:0])
    with pytest.raises(ValueError, match=re.escape("run must have at least one step, got seed 2 with none")):
        run_filter("kf", problem, empty)
    with pytest.raises(ValueError, match=re.escape("every must be >= 1 (steps between kept clouds), got 0")):
        CloudKeeper(0)
    assert CloudKeeper(1).every == 1


def test_chi2_band_and_mean_ci_by_hand():
    from estimation.cart.compare import _mean_ci, chi2_band
    # χ²(1) quantiles 0.000982, 5.0239; χ²(6) 1.2373, 14.4494, over 3 runs
    assert chi2_band(1, 1) == pytest.approx((0.00098207, 5.0238862), rel=1e-6)
    assert chi2_band(2, 3) == pytest.approx((1.2373442 / 3, 14.449375 / 3), rel=1e-6)
    for bad in ((0, 1), (1, 0)):
        with pytest.raises(ValueError, match=re.escape(f"dof_per_run and runs must be >= 1, got {bad[0]} and {bad[1]}")):
            chi2_band(*bad)
    # 1, 2, 3, 4: mean 2.5, sd (ddof=1) √(5/3) = 1.29099, CI 1.96 · 1.29099 / √4 = 1.26517
    m, ci = _mean_ci([1, 2, 3, 4])
    assert m == 2.5 and ci == pytest.approx(1.96 * math.sqrt(5 / 3) / 2, rel=1e-12)
    assert _mean_ci([5]) == (5.0, 0.0)


def trace(scenario="s", filt="KF", particles=None, seed=0, nees=(1.0, 2.0), nis=(0.5, 1.0), loglik=(-1.0, -2.0),
          seconds=1e-3, pos=0.1, vel=0.2, smoothed=None, smoothed_rmse=math.nan):
    from estimation.cart.compare import FilterTrace
    T = len(nees)
    return FilterTrace(scenario, filt, particles, seed, np.zeros((T, 2)), np.zeros((T, 2, 2)), np.array(nees, float),
                       np.array(nis, float), np.array(loglik, float), seconds, pos, vel, smoothed=smoothed,
                       smoothed_rmse=smoothed_rmse)


def test_summarise_by_hand_at_the_band_edges():
    from estimation.cart.compare import chi2_band, summarise
    lo2, hi2 = chi2_band(2, 2)  # χ²(4)/2: 0.2422, 5.5721
    lo1, hi1 = chi2_band(1, 2)  # χ²(2)/2: 0.02532, 3.6889
    # per-step averages over the 2 runs: NEES exactly lo, exactly hi, just above hi, 1 → 3 of 4 in band
    a = trace(seed=0, nees=(lo2, hi2, hi2 + 0.2, 0.5), nis=(lo1, hi1, np.nan, 0.01), loglik=(-1, -2, -3, -4),
              seconds=0.002, pos=0.1, vel=0.3)
    b = trace(seed=1, nees=(lo2, hi2, hi2, 1.5), nis=(lo1, hi1, 2.0, 0.01), loglik=(0, 0, 0, -2),
              seconds=0.006, pos=0.3, vel=0.5)
    row = summarise([a, b])
    assert row["nees"] == pytest.approx((lo2 + hi2 + (hi2 + 0.1) + 1.0) / 4)
    assert row["nees_in_band"] == 0.75 and (row["nees_lo"], row["nees_hi"]) == (lo2, hi2)
    # NIS: the NaN step averages its one reading (2.0); 0.01 is below lo1 → 3 of 4
    assert row["nis"] == pytest.approx((lo1 + hi1 + 2.0 + 0.01) / 4)
    assert row["nis_in_band"] == 0.75 and (row["nis_lo"], row["nis_hi"]) == (lo1, hi1)
    # RMSEs 0.1, 0.3: mean 0.2, sd 0.14142, CI 1.96 · 0.14142 / √2 = 0.196; log-liks −10, −2
    assert row["pos_rmse"] == pytest.approx(0.2) and row["pos_rmse_ci"] == pytest.approx(0.196)
    assert row["vel_rmse"] == pytest.approx(0.4) and row["vel_rmse_ci"] == pytest.approx(0.196)
    assert row["loglik"] == -6.0 and row["loglik_ci"] == pytest.approx(1.96 * math.sqrt(32) / math.sqrt(2))
    assert row["us_per_step"] == pytest.approx(1000.0, rel=1e-12)  # 8 ms over 8 steps: 1000 µs
    assert (row["scenario"], row["filter"], row["particles"], row["seeds"]) == ("s", "KF", None, 2)
    assert "smoothed_rmse" not in row
    with pytest.raises(ValueError, match="^" + re.escape("traces must hold at least one trace, got none") + "$"):
        summarise([])
    sm = summarise([trace(smoothed=np.zeros((2, 2)), smoothed_rmse=0.1), trace(smoothed=None, smoothed_rmse=0.3)])
    assert sm["smoothed_rmse"] == pytest.approx(0.2) and sm["smoothed_rmse_ci"] == pytest.approx(0.196)


def test_compare_result_summary_groups_in_the_runs_order():
    from estimation.cart.compare import CompareResult
    traces = [trace("b", "PF", 10, 0, pos=0.1), trace("a", "KF", None, 0, pos=0.5), trace("b", "PF", 10, 1, pos=0.3),
              trace("b", "PF", 20, 0, pos=0.7)]
    rows = CompareResult([], traces, {"b": [], "a": []}).summary()
    assert [(r["scenario"], r["filter"], r["particles"], r["seeds"]) for r in rows] == [
        ("b", "PF", 10, 2), ("b", "PF", 20, 1), ("a", "KF", None, 1)]
    assert rows[0]["pos_rmse"] == pytest.approx(0.2)
    # a scenario the runs do not name ranks 0, with the first named: the groups then stay in insertion order
    rows = CompareResult([], traces, {"a": []}).summary()
    assert [r["scenario"] for r in rows] == ["b", "a", "b"]


def test_write_rows_csv_json_and_the_refusal(tmp_path):
    import csv
    import json

    from estimation.cart.compare import CompareResult, write_rows
    rows = [{"a": 1, "b": 2.5}, {"a": 3, "c": "x"}]
    p = write_rows(rows, tmp_path / "new" / "sub" / "t.csv")  # the folders are made
    assert p == tmp_path / "new" / "sub" / "t.csv"
    assert p.read_text().splitlines() == ["a,b,c", "1,2.5,", "3,,x"]
    assert list(csv.DictReader(open(p)))[1] == {"a": "3", "b": "", "c": "x"}
    j = CompareResult(rows, [], {}).write(tmp_path / "t.json")
    assert j.read_text() == json.dumps(rows, indent=2)
    with pytest.raises(ValueError, match=re.escape(f"{tmp_path / 't.txt'}: the table is written as .csv or .json")):
        write_rows(rows, tmp_path / "t.txt")


def test_markdown_table_by_hand():
    from estimation.cart.compare import markdown_table
    row = {"scenario": "gaussian", "filter": "PF", "particles": 200, "pos_rmse": 0.012345, "pos_rmse_ci": 0.00123,
           "vel_rmse": 0.5, "vel_rmse_ci": 0.25, "nees": 2.345, "nees_lo": 1.48, "nees_hi": 2.59,
           "nees_in_band": 0.6, "nis": 1.0, "nis_lo": 0.5, "nis_hi": 1.5, "nis_in_band": 0.9,
           "us_per_step": 12.6, "loglik": -3.14}
    head = ("| scenario | filter | N | pos RMSE (95% CI) | vel RMSE (95% CI) | NEES [band] in-band | "
            "NIS [band] in-band | µs/step | log-lik |")
    line = ("| gaussian | PF | 200 | 0.0123 ± 0.0012 | 0.5000 ± 0.2500 | 2.35 [1.48, 2.59] 60% | "
            "1.00 [0.50, 1.50] 90% | 13 | -3.1 |")
    assert markdown_table([row]) == "\n".join([head, "|---|---|---:|---:|---:|---:|---:|---:|---:|", line])
    kf = {**row, "filter": "KF", "particles": None, "smoothed_rmse": 0.00456, "smoothed_rmse_ci": 0.0001}
    assert markdown_table([kf, row]).splitlines() == [
        head + " smoothed pos RMSE |", "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        line.replace("| PF | 200 |", "| KF |  |") + " 0.0046 ± 0.0001 |", line + " — |"]


def test_compare_runs_every_applicable_job_and_reports_each_seed():
    from estimation.cart.compare import compare
    done, rows_seen = [], []
    res = compare(["range", "gaussian"], ["kf", "pf", "apf"], particles=[8, 16], seeds=[4, 6], steps=5,
                  keep_clouds=2, smoothing=True,
                  on_run=lambda run, traces, result: done.append(
                      (run.scenario.name, run.seed, [(t.filter, t.particles) for t in traces], len(result.traces)))
                  or rows_seen.append(result.rows))
    pfs = [("PF", 8), ("PF", 16), ("APF", 8), ("APF", 16)]
    # the KF needs a linear sensor: not on range
    assert done == [("range", 4, pfs, 4), ("range", 6, pfs, 8),
                    ("gaussian", 4, [("KF", None)] + pfs, 13), ("gaussian", 6, [("KF", None)] + pfs, 18)]
    assert list(res.runs) == ["range", "gaussian"] and [r.seed for r in res.runs["gaussian"]] == [4, 6]
    assert all(len(r.truth) == 5 for r in res.runs["range"])
    assert [(r["scenario"], r["filter"], r["particles"], r["seeds"]) for r in res.rows] == [
        ("range", f, n, 2) for f, n in pfs] + [("gaussian", "KF", None, 2)] + [("gaussian", f, n, 2) for f, n in pfs]
    assert all("smoothed_rmse" in r for r in res.rows) and rows_seen == [[]] * 4  # the rows come at the end
    plain = compare(["gaussian"], ["pf"], particles=[5], seeds=[1], steps=2)
    assert plain.traces[0].clouds == [] and plain.traces[0].smoothed is None and "smoothed_rmse" not in plain.rows[0]
    rough = compare(["gaussian"], ["pf"], particles=[5], seeds=[1], steps=2, roughening=0.5)  # to the filter
    assert not np.array_equal(rough.traces[0].x, plain.traces[0].x)
    assert [c[0] for c in res.traces[0].clouds] == [0, 2, 4]


def test_compare_refusals_and_the_default_steps():
    from estimation.cart.compare import compare
    with pytest.raises(ValueError, match=re.escape(
            "filter must be one of ['kf', 'ekf', 'ukf', 'pf', 'apf'], got 'lqg'")):
        compare(["gaussian"], ["kf", "lqg"])
    with pytest.raises(ValueError, match=re.escape("particle counts must be >= 1, got 0")):
        compare(["gaussian"], ["kf"], particles=[5, 0])
    with pytest.raises(ValueError, match=re.escape("particles must name at least one count to run pf, apf, got none")):
        compare(["gaussian"], ["kf", "pf", "apf"], particles=[])
    res = compare(["gaussian"], ["kf"], particles=[], seeds=[1])  # no particle filter: no count needed
    from estimation.cart import get_scenario
    assert len(res.runs["gaussian"][0].truth) == get_scenario("gaussian").steps
    assert compare(["gaussian"], ["kf"], particles=[1], seeds=[1], steps=3).rows[0]["seeds"] == 1


def test_smooth_directly_none_without_history_and_a_given_seed():
    from estimation.cart.compare import SMOOTHING_JITTER, run_filter, smooth
    from estimation.smoothing import History, ffbs_mcmc, gaussian_transition
    problem, (run,) = cart_case()
    hist = History()
    tr = run_filter("pf", problem, run, 25, on_step=hist)
    assert smooth("pf", tr, problem, run) is None  # a particle filter without its history: no smoother
    assert smooth("ukf", tr, problem, run, hist) is None
    lin = problem.assumed
    log_f = gaussian_transition(lin.F, lin.G, problem.Q + SMOOTHING_JITTER, run.controls)
    want = ffbs_mcmc(hist, log_f, 25, np.random.default_rng(11)).mean(axis=1)
    np.testing.assert_array_equal(smooth("pf", tr, problem, run, hist, seed=np.random.default_rng(11)), want)


def test_run_filter_keeps_no_cloud_by_default_and_takes_a_one_step_run():
    import dataclasses

    from estimation.cart.compare import run_filter
    problem, (run,) = cart_case()
    assert run_filter("pf", problem, run, 20).clouds == []
    one = dataclasses.replace(run, truth=run.truth[:1])
    tr = run_filter("kf", problem, one)
    assert tr.x.shape == (1, 2) and tr.pos_rmse == pytest.approx(abs(tr.x[0, 0] - run.truth[0, 0]), rel=1e-12)


def test_mean_ci_of_float32_is_that_of_its_float64_copy():
    from estimation.cart.compare import _mean_ci
    v = np.array([0.1, 0.2, 0.4, 0.7], dtype=np.float32)  # in float32 the mean would be 0.35000002
    w = v.astype(np.float64)
    assert _mean_ci(v) == (float(w.mean()), 1.96 * float(w.std(ddof=1)) / 2)


def test_compare_progress_bar(capsys, monkeypatch):
    from estimation.cart.compare import compare
    compare(["gaussian"], ["kf", "ukf"], seeds=[1, 2], steps=3)
    assert capsys.readouterr().err == ""
    # tqdm's clock a second a reading: every update is drawn; no monitor thread, a lock of its own
    clock = iter(range(10_000))
    monkeypatch.setattr("tqdm.std.time", lambda: float(next(clock)))
    monkeypatch.setattr("tqdm.std.tqdm.monitor_interval", 0)
    monkeypatch.setattr("tqdm.std.tqdm._lock", threading.RLock(), raising=False)
    compare(["gaussian"], ["kf", "ukf"], seeds=[1, 2], steps=3, progress=True)
    err = capsys.readouterr().err
    assert "run/s]" in err and not err.endswith("\n")  # counted in runs; cleared at the end
    assert [int(n) for n in re.findall(r"(\d+)/4 ", err)] == [0, 1, 2, 3, 4]  # 2 filters × 2 seeds


# -- estimation/record.py --------------------------------------------------------------------
def recorded(tmp_path, write):
    """Whatever ``write(recorder)`` logs, read back."""
    from sim.recording import Recorder, read_recording
    with Recorder(tmp_path / "r.rrd") as rec:
        write(rec)
    return read_recording(tmp_path / "r.rrd")


def test_labels_and_weight_colours_by_hand():
    from estimation.record import _weight_colors, filter_label
    assert filter_label("PF", 200) == "PF-200" and filter_label("KF", None) == "KF" and filter_label("PF", 0) == "PF"
    # r = w / max: 0, ½, 1 → (255 r, 80 + 100 (1 − r), 255 (1 − r)), truncated to bytes
    got = _weight_colors(np.array([0.0, 1.0, 2.0]))
    assert got.dtype == np.uint8 and got.tolist() == [[0, 180, 255], [127, 130, 127], [255, 80, 0]]
    assert _weight_colors(np.zeros(2)).tolist() == [[0, 180, 255]] * 2  # all zero: no division


def test_a_cart_run_round_trips_and_the_refusals_name_the_file(tmp_path):
    from estimation.record import log_cart_run, read_cart_run, recorded_runs
    problem, runs = cart_case(steps=8, seeds=(2, 5))
    rec = recorded(tmp_path, lambda r: [log_cart_run(r, f"estimation/gaussian/seed{run.seed}", run) for run in runs])
    assert recorded_runs(rec) == {"gaussian": [2, 5]}
    steps, truth = rec.series("estimation/gaussian/seed5/truth")
    assert steps.tolist() == list(range(8)) and np.array_equal(truth, runs[1].truth)
    got_problem, got = read_cart_run(rec)  # the first seed by default
    assert got.seed == 2 and got_problem.scenario.steps == 8 and got.scenario.name == "gaussian"
    np.testing.assert_array_equal(got.truth, runs[0].truth)
    np.testing.assert_array_equal(got.controls, runs[0].controls)
    np.testing.assert_array_equal(got.measurements, runs[0].measurements)
    # times (k + 1) · frame_skip · timestep: the end of each step, as simulated
    np.testing.assert_allclose(got.times, 0.05 * np.arange(1, 9), rtol=1e-12)  # (k + 1) · 5 frames · 0.01 s
    np.testing.assert_allclose(got.times, runs[0].times, rtol=1e-12)  # as simulated
    assert got.x0_mean.tolist() == [0.0, 0.0]
    np.testing.assert_array_equal(got.P0, np.diag(np.square(problem.scenario.x0_std)))
    assert got.filter_seed.entropy == 2
    assert read_cart_run(rec, seed=5)[1].seed == 5
    with pytest.raises(ValueError, match=re.escape(
            f"{rec.path}: no range-scenario run recorded (record one with testbed estimate)")):
        read_cart_run(rec, "range")
    with pytest.raises(ValueError, match=re.escape(f"{rec.path}: seed 3 not recorded; the recording has seeds [2, 5]")):
        read_cart_run(rec, seed=3)


def test_a_cart_run_without_its_readings_is_refused(tmp_path):
    from estimation.record import read_cart_run
    _, (run,) = cart_case(steps=4)
    rec = recorded(tmp_path, lambda r: r.columns("estimation/gaussian/seed2/truth", run.truth, step=np.arange(4)))
    with pytest.raises(ValueError, match=re.escape(f"{rec.path}: the run lacks ")) as info:
        read_cart_run(rec)
    assert "measurement" in str(info.value)


def test_recorded_runs_reads_only_truths_of_seeds_and_the_identification(tmp_path):
    from estimation.record import recorded_runs

    def write(r):
        for entity in ("estimation/a/seed3/truth", "estimation/a/seed1/truth", "estimation/b/seed2/measurement",
                       "estimation/b/run2/truth", "estimation/c/seed4/truth/x", "estimation/identify/truth",
                       "estimation/identify/control", "other/d/seed5/truth", "estimation/summary/x/KF"):
            r.log(entity, __import__("rerun").Scalars([1.0]), step=0)
    assert recorded_runs(recorded(tmp_path, write)) == {"a": [1, 3], "identify": []}


def test_comparison_rows_and_estimates_round_trip(tmp_path):
    from estimation.cart.compare import compare
    from estimation.record import log_comparison, read_estimates, read_summary
    res = compare(["gaussian"], ["kf", "pf"], particles=[20], seeds=[1, 2, 3], steps=6, keep_clouds=3, smoothing=True)
    rec = recorded(tmp_path, lambda r: log_comparison(r, res, record_seeds=2))
    assert sorted(e for e in rec.entities if e.endswith("/truth")) == [
        "/estimation/gaussian/seed1/truth", "/estimation/gaussian/seed2/truth"]
    rows = read_summary(rec)
    assert [(r["scenario"], r["filter"]) for r in rows] == [("gaussian", "KF"), ("gaussian", "PF-20")]
    for got, want in zip(rows, res.rows, strict=True):
        assert [got[k] for k in ("pos_rmse", "vel_rmse", "nees", "nis", "loglik")] == pytest.approx(
            [want[k] for k in ("pos_rmse", "vel_rmse", "nees", "nis", "loglik")], rel=1e-12)
    est = read_estimates(rec, "gaussian", 2)
    tr = next(t for t in res.traces if t.filter == "PF" and t.seed == 2)
    assert set(est) == {"KF", "PF-20"} and set(est["PF-20"]) == {"position", "velocity", "nees", "nis", "smoothed"}
    sd = np.sqrt(tr.P[:, 1, 1])
    np.testing.assert_allclose(est["PF-20"]["velocity"], np.column_stack([tr.x[:, 1] - 2 * sd, tr.x[:, 1],
                                                                          tr.x[:, 1] + 2 * sd]), rtol=1e-12)
    np.testing.assert_array_equal(est["PF-20"]["smoothed"], tr.smoothed)
    # the clouds of the first seed only, at steps 0 and 3, and the true cart of the first run
    assert "/particles/gaussian/seed1/PF-20" in rec.entities and "/particles/gaussian/seed2/PF-20" not in rec.entities
    assert rec.table("particles/gaussian/seed1/PF-20").column("step").to_pylist() == [0, 3]
    first = res.runs["gaussian"][0]  # the true cart: the first run shown
    np.testing.assert_allclose(rec.poses("world/bodies/cart")[1][:, 0], first.truth[:, 0], rtol=1e-6)


class Posterior:
    """sysid's posterior as log_posterior reads it: chains and a summary."""

    damping, sigma = np.array([0.5, 0.7, 0.6]), np.array([0.05, 0.04, 0.06])

    def summary(self):
        return {"damping": {"mean": 0.6, "lo": 0.51, "hi": 0.69, "true": 0.62, "ess": 3.0},
                "sigma": {"mean": 0.05, "lo": 0.041, "hi": 0.059, "true": 0.05, "ess": 3.0}}


def test_identification_round_trips(tmp_path):
    from estimation.record import log_chain, log_identification, read_identification
    _, (run,) = cart_case(steps=4)
    comparison = {"tuned": {"damping": 0.6, "sigma": 0.05, "pos_rmse": 0.01},
                  "mistuned": {"damping": 0.3, "sigma": 0.05, "pos_rmse": 0.03}}

    def write(r):
        log_identification(r, run, Posterior(), comparison)
        log_chain(r, 3, np.array([0.65, 0.55]), np.array([0.045, 0.055]))  # a later block: samples 3 and 4
    rec = recorded(tmp_path, write)
    got = read_identification(rec)
    assert got["damping"].tolist() == [0.5, 0.7, 0.6, 0.65, 0.55]
    assert got["sigma"].tolist() == [0.05, 0.04, 0.06, 0.045, 0.055]
    assert rec.series("mcmc/sigma")[0].tolist() == [0, 1, 2, 3, 4]
    assert {k: v.tolist() for k, v in got["summary"].items()} == {
        "damping": [0.6, 0.51, 0.69, 0.62], "sigma": [0.05, 0.041, 0.059, 0.05]}
    assert rec.series("estimation/identify/kf/mistuned")[1][-1].tolist() == [0.3, 0.05, 0.03]
    assert rec.series("estimation/identify/kf/tuned")[1][-1].tolist() == [0.6, 0.05, 0.01]
    np.testing.assert_array_equal(rec.series("estimation/identify/truth")[1], run.truth)
    chain_only = recorded(tmp_path / "c", lambda r: log_chain(r, 0, np.array([1.0]), np.array([2.0])))
    assert read_identification(chain_only)["summary"] == {}
    assert read_identification(recorded(tmp_path / "n", lambda r: None)) is None


def loop_run(scenario, estimator, seed, T=3, shift=0.0):
    from types import SimpleNamespace
    k = np.arange(T, dtype=float) + shift
    return SimpleNamespace(scenario=scenario, estimator=estimator, seed=seed, truth=np.column_stack([k, -k]),
                           reference=np.column_stack([k + 1, k]), estimate=np.column_stack([k + 0.5, -k]),
                           forces=2 * k, costs=k ** 2)


def test_control_runs_and_rows_round_trip(tmp_path):
    from estimation.record import log_control_rows, log_control_run, read_control

    def write(r):
        log_control_run(r, loop_run("gaussian", "pf:lag-5", 3))
        log_control_run(r, loop_run("gaussian", "truth", 1, shift=1.0))
        log_control_rows(r, [{"scenario": "gaussian", "estimator": "pf:lag-5", "cost": 4.5, "rmse": 0.1}],
                         ("cost", "rmse", "missing"))
        r.log("control/gaussian/seed1/truth/extra", __import__("rerun").Scalars([0.0]), step=0)  # not a column
        r.log("aaa/first", __import__("rerun").Scalars([0.0]), step=0)  # another layer's, read past
    rec = recorded(tmp_path, write)
    got = read_control(rec)
    assert list(got["runs"]) == [("gaussian", 1, "truth"), ("gaussian", 3, "pf-lag-5")]  # sorted; ':' made '-'
    run = got["runs"][("gaussian", 3, "pf-lag-5")]
    assert sorted(run) == ["cost", "estimate", "force", "reference", "truth"]
    assert run["truth"].tolist() == [[0, 0], [1, -1], [2, -2]] and run["cost"][:, 0].tolist() == [0, 1, 4]
    assert run["force"][:, 0].tolist() == [0, 2, 4] and run["reference"][0].tolist() == [1, 0]
    assert run["estimate"][2].tolist() == [2.5, -2]
    assert rec.series("control/gaussian/seed3/pf-lag-5/cost")[0].tolist() == [0, 1, 2]
    s = got["summary"][("gaussian", "pf-lag-5")]
    assert s[:2].tolist() == [4.5, 0.1] and np.isnan(s[2])
    assert read_control(recorded(tmp_path / "n", lambda r: None)) is None
    only_rows = recorded(tmp_path / "s", lambda r: log_control_rows(
        r, [{"scenario": "a", "estimator": "kf", "cost": 1.0}], ("cost",)))
    assert read_control(only_rows) == {"runs": {}, "summary": {("a", "kf"): pytest.approx([1.0])}}


def test_the_map_round_trips(tmp_path):
    from estimation.record import log_map, read_map
    lay = parse_layout("S.#\n#.G", name="m", cell_size=2.0)
    rec = recorded(tmp_path, lambda r: log_map(r, lay))
    occupied, s = read_map(rec)
    assert s == 2.0 and occupied.tolist() == [[False, False, True], [True, False, False]]
    # the boxes in the map frame: column c, row r at ((c + ½) s, (r + ½) s), half a cell each way
    boxes = rec.static("localize/map")
    assert boxes["Boxes2D:centers"][0].as_py() == [[5.0, 1.0], [1.0, 3.0]]
    assert boxes["Boxes2D:half_sizes"][0].as_py() == [[1.0, 1.0], [1.0, 1.0]]
    assert boxes["Boxes2D:colors"][0].as_py() == [(90 << 24) + (90 << 16) + (90 << 8) + 255]  # grey walls
    assert rec.static("localize/map/size")["Scalars:scalars"][0].as_py() == [2.0, 3.0, 2.0]
    open_map = recorded(tmp_path / "o", lambda r: log_map(r, parse_layout("S.G", name="o")))
    occupied, s = read_map(open_map)
    assert s == 1.0 and occupied.tolist() == [[False, False, False]]
    assert read_map(recorded(tmp_path / "n", lambda r: None)) is None


def walk_case():
    """One walk of 2 steps on a 2 × 3 maze of 2 m cells: the truth, an MCL track with a covariance,
    an HMM track (no heading), a method with no tracks, and a 3-particle cloud."""
    from types import SimpleNamespace
    lay = parse_layout("S.#\n#.G", name="m", cell_size=2.0)
    poses = np.array([[1.0, 3.0, 0.0], [3.0, 3.0, np.pi / 2], [3.0, 1.0, np.pi]])
    walk = SimpleNamespace(steps=2, poses=poses, ranges=np.full((3, 4), 0.5), cells=np.array([0, 1, 2]))
    cov = np.array([[0.25, 0.1], [-0.1, 0.04]])  # its symmetric part: diag(0.25, 0.04)
    mcl = SimpleNamespace(poses=poses + [0.3, -0.4, 0.0], cov=np.tile(cov, (3, 1, 1)))
    hmm = SimpleNamespace(poses=np.column_stack([poses[:, :2], np.full(3, np.nan)]), cov=None,
                          beliefs=np.tile([0.5, 0.25, 0.25, 0.0], (3, 1)))
    angles = []
    setup = SimpleNamespace(lay=lay, angles=angles, table=SimpleNamespace(
        expected=lambda x, y, a: angles.append(np.array(a)) or np.full(len(x), 1.5)))
    result = SimpleNamespace(seeds=[7, 9], walks=[walk, walk], tracks={"mcl": [mcl, mcl], "hmm": [hmm, hmm], "none": []})
    cloud_poses = np.array([[1.0, 3.0, 0.5], [1.5, 2.5, -2.0], [0.5, 3.5, 3.0]])
    cloud = [(cloud_poses + t, np.roll([0.1, 1.0, 0.4], t)) for t in range(3)]
    return lay, walk, mcl, result, setup, cloud


def test_a_walk_round_trips(tmp_path):
    from estimation.record import (
        log_localization,
        read_cloud,
        read_localization,
        read_view_strips,
    )
    lay, walk, mcl, result, setup, cloud = walk_case()
    summary = [{"method": "mcl", "rmse": 0.5, "hits": 2}, {"method": "hmm", "note": "not run"}]
    seeds = []
    rec = recorded(tmp_path, lambda r: seeds.append(log_localization(
        r, result, setup, record_seeds=1, clouds={7: cloud}, summary=summary, keys=("rmse", "hits"))))
    assert seeds == [[7]] and not any(e.startswith("/localize/9") for e in rec.entities)
    got = read_localization(rec)
    assert list(got["seeds"]) == [7] and set(got["seeds"][7]["poses"]) == {"mcl", "hmm"}
    np.testing.assert_array_equal(got["seeds"][7]["truth"], walk.poses)
    np.testing.assert_array_equal(got["seeds"][7]["poses"]["mcl"], mcl.poses)
    assert {k: v.tolist() for k, v in got["summary"].items()} == {"mcl": [0.5, 2.0]}  # a row with a note: none
    # MCL is off by (0.3, −0.4): 0.5 m at every step
    np.testing.assert_allclose(rec.series("localize/7/mcl/error")[1][:, 0], [0.5, 0.5, 0.5], rtol=1e-12)
    assert rec.series("localize/7/hmm/error")[1][:, 0].tolist() == [0.0, 0.0, 0.0]
    # the measured rays at step 1 from (3, 3), heading north: 0.5 m north, west, south, east
    rays = read_view_strips(rec, 7, "rays/measured")
    assert sorted(rays) == [0, 1, 2]
    ends = np.array([strip[1] for strip in rays[1]])
    assert all(strip[0].tolist() == [3.0, 3.0] for strip in rays[1])
    np.testing.assert_allclose(ends, [[3.0, 3.5], [2.5, 3.0], [3.0, 2.5], [3.5, 3.0]], atol=1e-5)
    # the expected rays from the MCL estimate (1.3, 2.6) at step 0, heading east, 1.5 m each
    expected = read_view_strips(rec, 7, "rays/expected")[0]
    np.testing.assert_allclose([s[1] for s in expected], [[2.8, 2.6], [1.3, 4.1], [-0.2, 2.6], [1.3, 1.1]], atol=1e-5)
    # the 2σ ellipse of diag(0.25, 0.04): semi-axes 1 m (x) and 0.4 m (y) around the estimate, 32 points
    (ellipse,) = read_view_strips(rec, 7, "mcl/ellipse")[2]
    d = ellipse - mcl.poses[2, :2]
    assert ellipse.shape == (32, 2) and d[0] == pytest.approx([0.0, 0.4], abs=1e-6) and d[-1] == pytest.approx([0.0, 0.4], abs=1e-6)
    np.testing.assert_allclose((d[:, 0] / 1.0) ** 2 + (d[:, 1] / 0.4) ** 2, 1.0, rtol=1e-5)  # float32
    assert read_view_strips(rec, 7, "hmm/ellipse") == {} and read_view_strips(rec, 9, "rays/measured") == {}
    # the cloud back in world metres and headings, at each step
    poses, weights = read_cloud(rec, 7, 1)
    np.testing.assert_allclose(poses[:, :2], cloud[1][0][:, :2], rtol=1e-12)
    np.testing.assert_allclose(np.cos(poses[:, 2] - cloud[1][0][:, 2]), 1.0, rtol=1e-12)
    assert weights.tolist() == pytest.approx([0.4, 0.1, 1.0])  # step 1's, not the last
    # the expected rays were asked at the estimate's heading plus the 4 beams' quarter turns
    np.testing.assert_allclose(setup.angles[1], np.pi / 2 + np.array([0, 0.5, 1, 1.5]) * np.pi, rtol=1e-12)
    with pytest.raises(KeyError, match=re.escape(f"{rec.path}: no MCL cloud recorded for seed 9")):
        read_cloud(rec, 9, 0)


def test_a_walks_views_by_hand(tmp_path):
    from estimation.record import log_walk
    lay, walk, mcl, result, setup, cloud = walk_case()
    rec = recorded(tmp_path, lambda r: log_walk(r, result, 1, setup, cloud))  # the second walk: seed 9
    H = 4.0  # 2 rows of 2 m: the map frame's y is 4 − y
    truth = rec.table("localize/9/view/truth")
    assert truth.column("step").to_pylist() == [0, 1, 2]
    assert truth.column("Arrows2D:origins").to_pylist()[1] == [[3.0, H - 3.0]]
    np.testing.assert_allclose(truth.column("Arrows2D:vectors").to_pylist()[1], [[0.0, -0.4]], atol=1e-7)
    est = rec.table("localize/9/view/mcl")
    np.testing.assert_allclose(est.column("Arrows2D:origins").to_pylist()[0], [[1.3, H - 2.6]], rtol=1e-6)
    hmm = rec.table("localize/9/view/hmm")  # no heading: a point, not an arrow
    assert hmm.column("Points2D:positions").to_pylist()[2] == [[3.0, H - 1.0]]
    parts = rec.table("localize/9/mcl/particles")
    def rgb(table, column="Arrows2D:colors", row=0):
        return [[c >> 24 & 255, c >> 16 & 255, c >> 8 & 255] for c in table.column(column).to_pylist()[row]]
    assert rgb(truth) == [[0, 200, 0]] and truth.column("Arrows2D:radii").to_pylist()[0] == pytest.approx([0.03])
    rays = rec.table("localize/9/view/rays/measured")
    assert rgb(rays, "LineStrips2D:colors") == [[0, 160, 255]]
    assert rays.column("LineStrips2D:radii").to_pylist()[0] == pytest.approx([0.01])
    assert rgb(rec.table("localize/9/view/rays/expected"), "LineStrips2D:colors") == [[255, 140, 0]]
    assert rgb(est) == [[220, 0, 0]] and est.column("Arrows2D:radii").to_pylist()[0] == pytest.approx([0.03])
    ellipse = rec.table("localize/9/view/mcl/ellipse")
    assert rgb(ellipse, "LineStrips2D:colors") == [[220, 0, 0]]
    assert ellipse.column("LineStrips2D:radii").to_pylist()[0] == pytest.approx([0.01])
    assert rgb(hmm, "Points2D:colors") == [[200, 0, 200]]
    assert hmm.column("Points2D:radii").to_pylist()[0] == pytest.approx([0.1])
    # the cloud at step 1: arrows of 0.12 m, shaded by weight / max: 0.4, 0.1, 1 → (255, 255 (1 − shade) twice)
    np.testing.assert_allclose(parts.column("Arrows2D:origins").to_pylist()[1], [[2.0, H - 4.0], [2.5, H - 3.5],
                                                                                 [1.5, H - 4.5]], atol=1e-6)
    np.testing.assert_allclose(parts.column("Arrows2D:vectors").to_pylist()[0][0],
                               [0.12 * np.cos(0.5), -0.12 * np.sin(0.5)], rtol=1e-6)
    # step 0: 0.1, 1, 0.4 → 255 · 0.9 = 229.5, 0, 255 · 0.6 = 153, truncated
    assert rgb(parts) == [[255, 229, 229], [255, 0, 0], [255, 153, 153]]
    assert parts.column("Arrows2D:radii").to_pylist()[0] == pytest.approx([0.008])
    assert rec.tensor("localize/9/mcl/weights", at=1).tolist() == pytest.approx([0.4, 0.1, 1.0])
    belief = rec.table("localize/9/hmm/belief")
    assert belief is not None and belief.column("step").to_pylist() == [0, 1, 2]
    assert "/localize/9/view/none" not in rec.entities


def test_a_compared_run_by_hand(tmp_path):
    from estimation.record import log_compared_run, read_estimates
    _, (run,) = cart_case(steps=3)
    tr = trace("gaussian", "PF", 3, 2, nees=(1.0, math.inf, 2.0), nis=(0.5, math.nan, 1.5), loglik=(0, 0, 0))
    tr.x = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    tr.P = np.array([np.diag([0.25, 1.0]), np.diag([1.0, 4.0]), np.diag([-1e-12, 0.04])])  # a rounded-negative var
    cloud = np.array([[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]])
    tr.clouds = [(1, cloud, np.array([0.0, 1.0, 3.0]))]
    rec = recorded(tmp_path, lambda r: log_compared_run(r, run, [tr], first=True, world=True))
    est = read_estimates(rec, "gaussian", 2)["PF-3"]
    # [x − 2σ, x, x + 2σ]: σ = 0.5, 1, 0 (a negative variance counts as none); velocity σ = 1, 2, 0.2
    assert est["position"].tolist() == [[0.0, 1.0, 2.0], [1.0, 3.0, 5.0], [5.0, 5.0, 5.0]]
    np.testing.assert_allclose(est["velocity"], [[0.0, 2.0, 4.0], [0.0, 4.0, 8.0], [5.6, 6.0, 6.4]], rtol=1e-12)
    assert est["nees"][[0, 2], 0].tolist() == [1.0, 2.0] and np.isnan(est["nees"][1, 0])
    assert est["nis"][[0, 2], 0].tolist() == [0.5, 1.5] and np.isnan(est["nis"][1, 0]) and "smoothed" not in est
    pts = rec.table("particles/gaussian/seed2/PF-3")
    assert pts.column("step").to_pylist() == [1]
    np.testing.assert_allclose(pts.column("Points2D:positions").to_pylist()[0], cloud, rtol=1e-6)
    assert pts.column("Points2D:radii").to_pylist()[0] == pytest.approx([0.003])
    # weights 0, 1, 3 → r = 0, ⅓, 1: (0, 180, 255), (85, 146, 170), (255, 80, 0)
    rgba = pts.column("Points2D:colors").to_pylist()[0]
    assert [[c >> 24 & 255, c >> 16 & 255, c >> 8 & 255] for c in rgba] == [[0, 180, 255], [85, 146, 170], [255, 80, 0]]
    assert pts.column("sim_time").to_pylist()[0].total_seconds() == pytest.approx(run.times[1])
    # the true cart: at (x, 0, z0) along the run, unrotated
    from estimation.cart import CartProblem
    model = CartProblem("gaussian").model
    z0 = float(model.body_pos[model.body("cart").id][2])
    index, trans, quat = rec.poses("world/bodies/cart")
    assert index.tolist() == [0, 1, 2]
    np.testing.assert_allclose(trans, np.column_stack([run.truth[:, 0], [0, 0, 0], [z0] * 3]), rtol=1e-6)  # float32
    assert np.asarray(quat).tolist() == [[0.0, 0.0, 0.0, 1.0]] * 3
    later = recorded(tmp_path / "l", lambda r: log_compared_run(r, run, [tr], first=False, world=False))
    assert "/particles/gaussian/seed2/PF-3" not in later.entities and "/world/bodies/cart" not in later.entities


# -- estimation/maze/compare.py --------------------------------------------------------------
def errs_case(errs, yaw_err=None, kidnap=None, cell_size=1.0):
    """A walk along x at y = 0 and a track off by ``errs`` in x (and ``yaw_err`` in heading)."""
    from types import SimpleNamespace
    T1 = len(errs)
    truth = np.column_stack([np.arange(T1, dtype=float), np.zeros(T1), np.zeros(T1)])
    est = truth + np.column_stack([errs, np.zeros(T1), np.zeros(T1) if yaw_err is None else yaw_err])
    return SimpleNamespace(poses=truth, cell_size=cell_size, kidnap=kidnap), SimpleNamespace(poses=est)


def test_score_by_hand_at_the_half_cell_and_tail_boundaries():
    from estimation.maze.compare import Score, score
    w, tr = errs_case([2.0, 0.6, 0.5, 0.1, 0.4, 0.2], yaw_err=[0, 0, 0, 0.1, -0.2, 2 * math.pi + 0.3])
    s = score(w, tr, tail=3)
    # the last 3 under ½; converged from step 3 (0.5 is not under ½): RMSE √((0.01 + 0.16 + 0.04) / 3)
    assert s.success and s.converged == 3 and s.recovered is None and s.recovery is None
    assert s.rmse == pytest.approx(math.sqrt(0.07), rel=1e-12) and s.heading == pytest.approx(0.2, rel=1e-9)
    assert not score(w, tr, tail=4).success  # reaches the 0.5
    assert not score(w, tr, tail=10).success  # a tail longer than the walk: every step
    assert score(w, tr).success is False and score(w, tr, tail=1).success is True  # the default tail is 10
    w2, tr2 = errs_case([0.2, 0.4, 0.45], cell_size=2.0)  # half of a 2 m cell is 1 m
    assert score(w2, tr2) == Score(True, 0, pytest.approx(math.sqrt((0.04 + 0.16 + 0.2025) / 3)), 0.0)
    w3, tr3 = errs_case([0.1, 0.6])
    s3 = score(w3, tr3, tail=1)
    assert not s3.success and s3.converged is None and math.isnan(s3.rmse) and math.isnan(s3.heading)
    w4, tr4 = errs_case([0.1, 0.2], yaw_err=[0.0, math.nan])  # no heading: NaN
    s4 = score(w4, tr4, tail=1)
    assert s4.converged == 0 and math.isnan(s4.heading)
    with pytest.raises(ValueError, match=re.escape("tail must be >= 1, got 0")):
        score(w, tr, tail=0)


def test_score_of_a_kidnap_by_hand():
    from estimation.maze.compare import score
    w, tr = errs_case([0.6, 0.1, 0.2, 3.0, 2.0, 0.3, 0.1], kidnap=3)
    s = score(w, tr, tail=2, within=2)
    # before the kidnap: converged at 1, RMSE √((0.01 + 0.04) / 2); back under ½ from step 5: 2 moves
    assert s.success and s.converged == 1 and s.rmse == pytest.approx(math.sqrt(0.025), rel=1e-12)
    assert s.recovered is True and s.recovery == 2
    assert score(w, tr, tail=2, within=1).recovered is False and score(w, tr, tail=2, within=1).recovery == 2
    assert score(w, tr, tail=3, within=2).recovered is False  # recovered must also end a success
    assert score(w, tr, tail=2).recovered is True  # within 40 by default
    w5, tr5 = errs_case([0.1] + [3.0] * 41 + [0.1], kidnap=1)  # kidnapped at 1, back under ½ at 42: 41 moves
    assert score(w5, tr5, tail=1).recovery == 41 and score(w5, tr5, tail=1).recovered is False
    w6, tr6 = errs_case([0.1] + [3.0] * 40 + [0.1], kidnap=1)  # 40 moves: in time
    assert score(w6, tr6, tail=1).recovered is True
    w2, tr2 = errs_case([0.1, 0.1, 3.0, 2.0], kidnap=2)
    s2 = score(w2, tr2, tail=1)
    assert s2.recovered is False and s2.recovery is None and s2.converged == 0
    w3, tr3 = errs_case([0.6, 0.7, 0.1, 0.1], kidnap=2)  # never settled before the kidnap
    assert score(w3, tr3, tail=1).converged is None


def test_settle_by_hand():
    from estimation.maze.compare import _settle
    err = np.array([0.1, 0.9, 0.2, 0.3, 0.8])
    assert _settle(err, 0.5, 0, 4) == 2 and _settle(err, 0.5, 2, 4) == 2 and _settle(err, 0.5, 0, 5) is None
    assert _settle(err, 0.9, 0, 4) == 2 and _settle(err, 0.95, 0, 5) == 0  # err >= ok is out


def test_wrap_by_hand():
    from estimation.maze.compare import wrap
    np.testing.assert_allclose(wrap([0.0, math.pi + 0.5, -math.pi - 0.5, 4 * math.pi + 1.0]),
                               [0.0, 0.5 - math.pi, math.pi - 0.5, 1.0], atol=1e-12)
    assert wrap(math.pi) == pytest.approx(-math.pi)  # [−π, π)


def scored(method_scores, steps=(4, 6), seconds=(0.01, 0.02), particles=None, confidence=None, kidnap=None):
    from types import SimpleNamespace
    walks = [SimpleNamespace(steps=s, kidnap=kidnap, cells=np.array([0, 1, 2])) for s in steps]
    tracks = [SimpleNamespace(seconds=sec, particles=None if particles is None else np.array(particles[i], float),
                              confidence=None if confidence is None else np.array(confidence[i]),
                              cells=np.array([0, 1, 1])) for i, sec in enumerate(seconds)]
    return walks, tracks, method_scores


def test_summarise_by_hand():
    from estimation.maze.compare import Score, summarise
    scores = [Score(True, 2, 0.1, 0.2), Score(False, None, math.nan, math.nan), Score(True, 4, 0.3, math.nan)]
    walks, tracks, _ = scored(scores, steps=(4, 6, 9), seconds=(0.01, 0.02, 0.03), particles=[[10, 30], [20], [60]])
    row = summarise("mcl", walks, tracks, scores, global_=True)
    # converged 2 and 4: median 3; RMSE 0.1, 0.3: mean 0.2, CI 1.96 · 0.1414 / √2 = 0.196; heading 0.2 rad alone
    assert row == {"method": "mcl", "seeds": 3, "success": pytest.approx(2 / 3), "converge_median": 3.0,
                   "rmse": pytest.approx(0.2), "rmse_ci": pytest.approx(0.196), "heading_deg": pytest.approx(
                       math.degrees(0.2)), "particles": pytest.approx((20 + 20 + 60) / 3),
                   "ms_per_step": pytest.approx(1e3 * 0.06 / 22), "note": ""}  # 5 + 7 + 10 steps
    none = [Score(False, None, math.nan, math.nan)]
    walks, tracks, _ = scored(none, steps=(3,), seconds=(0.0,))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # NaN for no figures, not numpy's mean or std of nothing
        row = summarise("hmm", walks, tracks, none, global_=False)
        one = summarise("hmm", walks, tracks, [Score(True, 1, 0.1, 0.1)], global_=False)
    assert one["rmse"] == 0.1 and math.isnan(one["rmse_ci"])  # one walk: no interval
    assert all(math.isnan(row[k]) for k in ("converge_median", "rmse", "rmse_ci", "heading_deg", "particles"))
    assert "recovered" not in row and "ece" not in row
    with pytest.raises(ValueError, match=re.escape("walks must hold at least one walk, got none")):
        summarise("mcl", [], [], [], global_=True)
    assert summarise("ukf", walks, [], [], global_=True) == {
        "method": "ukf", "note": "cannot localise globally (one Gaussian, one hypothesis)"}


def test_summarise_kidnaps_and_calibration():
    from estimation.maze.compare import Score, reliability, summarise
    scores = [Score(True, 1, 0.1, 0.1, True, 3), Score(True, 1, 0.1, 0.1, True, 6), Score(True, 1, 0.1, 0.1, False, 9),
              Score(False, 1, 0.1, 0.1, None, None)]
    conf = [[0.9, 0.6, 0.3]] * 4
    walks, tracks, _ = scored(scores, steps=(2, 2, 2, 2), seconds=(0.0,) * 4, confidence=conf, kidnap=1)
    row = summarise("mcl", walks, tracks, scores, global_=True)
    assert row["recovered"] == 0.5 and row["recovery_median"] == 4.5  # 3 and 6, not the unrecovered 9
    assert row["ece"] == reliability(walks, tracks)[1] and row["ece"] > 0
    lost = [Score(True, 1, 0.1, 0.1, False, None)]
    walks, tracks, _ = scored(lost, steps=(2,), seconds=(0.0,), kidnap=1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no median of nothing
        row = summarise("mcl", walks, tracks, lost, global_=True)
    assert row["recovered"] == 0.0 and math.isnan(row["recovery_median"])


def test_reliability_by_hand():
    from types import SimpleNamespace

    from estimation.maze.compare import reliability
    walks = [SimpleNamespace(cells=np.array([0, 1, 2])), SimpleNamespace(cells=np.array([3, 4]))]
    tracks = [SimpleNamespace(confidence=np.array([0.05, 0.15, 0.15]), cells=np.array([0, 0, 2])),
              SimpleNamespace(confidence=np.array([1.0, 0.95]), cells=np.array([3, 0]))]
    table, ece = reliability(walks, tracks)
    # bins: 0.05 → 0 (right), 0.15 twice → 1 (one right), 1.0 and 0.95 → 9 (one right)
    assert table == [{"lo": 0.0, "hi": 0.1, "steps": 1, "reported": 0.05, "right": 1.0},
                     {"lo": 0.1, "hi": 0.2, "steps": 2, "reported": 0.15, "right": 0.5},
                     {"lo": 0.9, "hi": 1.0, "steps": 2, "reported": pytest.approx(0.975), "right": 0.5}]
    # ECE = (1 · 0.95 + 2 · 0.35 + 2 · 0.475) / 5 = 0.52
    assert ece == pytest.approx(0.52, rel=1e-12)
    table, ece = reliability(walks, tracks, bins=2)  # 0.05, 0.15, 0.15 → 0; 1.0, 0.95 → 1
    assert [(r["lo"], r["hi"], r["steps"]) for r in table] == [(0.0, 0.5, 3), (0.5, 1.0, 2)]
    assert ece == pytest.approx((3 * abs(2 / 3 - 0.35 / 3) + 2 * 0.475) / 5, rel=1e-12)


def test_markdown_table_by_hand_with_a_note_a_kidnap_and_calibration():
    from estimation.maze.compare import markdown_table
    row = {"method": "mcl", "seeds": 4, "success": 0.75, "converge_median": 3.0, "rmse": 0.12345, "rmse_ci": 0.0456,
           "heading_deg": 4.56, "particles": 2345.6, "ms_per_step": 1.234, "note": ""}
    plain = markdown_table([row, {"method": "ukf", "note": "cannot"}])
    assert plain.splitlines() == [
        "| method | success | steps to converge (median) | RMSE after (95% CI) | heading error | particles | ms/step |",
        "|---|---:|---:|---:|---:|---:|---:|",
        "| mcl | 75% of 4 | 3 | 0.123 ± 0.046 | 4.6° | 2,346 | 1.23 |",
        "| ukf | cannot | | | | | |"]
    lost = {**row, "converge_median": math.nan, "rmse": math.nan, "rmse_ci": math.nan, "heading_deg": math.nan,
            "particles": math.nan, "recovered": 0.5, "recovery_median": 7.0, "ece": 0.0123}
    full = markdown_table([lost, {**row, "recovered": None}, {"method": "ukf", "note": "cannot"}]).splitlines()
    assert full[0].endswith("| ms/step | recovered | recovery (median moves) | ECE |")
    assert full[1] == "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    assert full[2] == "| mcl | 75% of 4 | — | — ± — | —° | — | 1.23 | 50% | 7 | 0.012 |"
    assert full[3] == "| mcl | 75% of 4 | 3 | 0.123 ± 0.046 | 4.6° | 2,346 | 1.23 | — | — | — |"
    assert full[4] == "| ukf | cannot |" + " |" * 8


def test_reliability_table_and_the_results_rows_and_head():
    from types import SimpleNamespace

    from estimation.maze.compare import LocalizeResult, Score, reliability_table
    walks = [SimpleNamespace(steps=2, kidnap=None, cells=np.array([0, 1, 2])) for _ in range(2)]
    mcl = [SimpleNamespace(seconds=0.0, particles=None, confidence=np.array([0.05, 0.15, 0.95]),
                           cells=np.array([0, 0, 2])) for _ in range(2)]
    hmm = [SimpleNamespace(seconds=0.0, particles=None, confidence=np.array([0.55, 0.55, 0.55]),
                           cells=np.array([0, 1, 2])) for _ in range(2)]
    ukf = [SimpleNamespace(seconds=0.0, particles=None, confidence=None) for _ in range(2)]
    sc = [Score(True, 0, 0.1, 0.1)] * 2
    res = LocalizeResult("g", [3, 4], walks, {"mcl": mcl, "hmm": hmm, "ukf": ukf, "none": []},
                         {"mcl": sc, "hmm": sc, "ukf": sc, "none": []}, True)
    text = reliability_table(res, bins=4).splitlines()
    # mcl: 0.05, 0.15 → bin 0 (one right of 2), 0.95 → bin 3 (right); hmm: 0.55 → bin 2, all right
    assert text == ["| reported p(cell) | mcl: steps, right | hmm: steps, right |", "|---|---:|---:|",
                    "| 0.0–0.2 | 4, 50% | — |", "| 0.2–0.5 | — | — |", "| 0.5–0.8 | — | 6, 100% |",
                    "| 0.8–1.0 | 2, 100% | — |", f"| ECE | {(4 * 0.4 + 2 * 0.05) / 6:.3f} | 0.450 |"]
    assert reliability_table(LocalizeResult("g", [], [], {"ukf": ukf}, {}, True)) == ""
    assert [r["method"] for r in res.rows()] == ["mcl", "hmm", "ukf", "none"] and res.rows()[3]["note"]
    assert LocalizeResult("g", [3], [], {"mcl": []}, {"mcl": []}, True).rows() == []
    head = res.head(1)
    assert head.seeds == [3] and head.walks == walks[:1] and head.tracks["mcl"] == mcl[:1]
    assert head.scores["hmm"] == sc[:1] and (head.layout, head.global_) == ("g", True)


def scripted_walk(cells, actions):
    """A Walk on GRID's cells at yaw 0 whose 4 ranges say each cell's walls (ScriptedMaze's readings)."""
    from estimation.maze.problem import Walk
    env = ScriptedMaze(GRID)
    ranges, poses = [], []
    for c in cells:
        env.cell = GRID.free_cells[c]
        ranges.append(env._obs()[5:])
        r, col = env.cell
        poses.append([(col + 0.5) * 2.0, (3 - r - 0.5) * 2.0, 0.0])
    return Walk(np.array(poses), np.array(actions), np.array(ranges), np.array(cells), cell_size=2.0)


def test_run_hmm_is_forward_filtering_by_hand():
    from types import SimpleNamespace

    from estimation.maze.compare import run_hmm
    # free cells of GRID in row-major order: 0 (0,0), 1 (0,1), 2 (0,2), 3 (1,0), 4 (1,2), 5 (2,0), 6 (2,1), 7 (2,2)
    w = scripted_walk([0, 1, 2, 4, 7], [2, 2, 3, 3])  # east, east, south, south
    setup = SimpleNamespace(lay=GRID, slip=0.2)
    symbols = np.array([wall_symbol(GRID, GRID.free_cells[c]) for c in w.cells])
    A = np.stack([transition_matrix(GRID, a, 0.2) for a in w.actions])
    B = sensor_matrix(GRID, 0.1)
    tr = run_hmm(setup, w, flip=0.1)
    np.testing.assert_allclose(tr.beliefs, forward(np.full(8, 1 / 8), A, B, symbols)[0], rtol=1e-10)
    best = tr.beliefs.argmax(axis=1)
    assert tr.method == "hmm" and tr.cells.tolist() == best.tolist()
    np.testing.assert_array_equal(tr.confidence, tr.beliefs[np.arange(5), best])
    # the centre of the best cell, (c + ½, rows − r − ½) · 2 m; no heading
    centres = np.array([[(c + 0.5) * 2, (3 - r - 0.5) * 2] for r, c in GRID.free_cells])
    np.testing.assert_array_equal(tr.poses[:, :2], centres[best])
    assert np.isnan(tr.poses[:, 2]).all() and tr.seconds > 0
    start = run_hmm(setup, w, flip=0.1, start=0)
    np.testing.assert_allclose(start.beliefs, forward(np.eye(8)[0], A, B, symbols)[0], rtol=1e-10)
    assert start.cells.tolist() == [0, 1, 2, 4, 7]
    # a belief the readings rule out (flip 0, the known start is the wrong cell) starts over uniform
    lost = run_hmm(setup, w, flip=0.0, start=7)
    assert lost.beliefs[0].tolist() == [1 / 8] * 8
    stay = run_hmm(setup, scripted_walk([0, 0], [0]), flip=0.1, start=0)  # action 0: stay
    assert stay.cells.tolist() == [0, 0] and stay.beliefs[1][0] == pytest.approx(1.0, abs=1e-3)


def test_compare_runs_each_method_on_each_walk_and_reports_them():
    from estimation.maze.compare import compare
    from estimation.maze.mcl import Recovery
    from estimation.maze.problem import MazeSetup
    setup = MazeSetup("grid3x3")
    calls, walks_done, recoveries = [], [], set()
    recovery = Recovery(0.01, 0.2)
    res = compare(setup, ["hmm", "mcl", "ukf"], seeds=[3, 5], steps=2, global_=True, particles=40,
                  recovery=recovery, both=True, callback=lambda m, s, t, state: calls.append((m, s, t, state.n))
                  or recoveries.add((m, state.recovery)),
                  on_walk=lambda i, r: walks_done.append((i, r.seeds, len(r.walks), len(r.tracks["mcl"]))))
    assert list(res.tracks) == ["hmm", "mcl", "mcl+recovery", "ukf"] and res.tracks["ukf"] == []  # globally
    assert res.seeds == [3, 5] and [w.steps for w in res.walks] == [2, 2] and res.global_ is True
    assert walks_done == [(0, [3], 1, 1), (1, [3, 5], 2, 2)]
    assert [c[:3] for c in calls] == [(m, s, t) for s in (3, 5) for m in ("mcl", "mcl+recovery") for t in range(3)]
    assert all(n == 40 for *_, n in calls)
    assert recoveries == {("mcl", None), ("mcl+recovery", recovery)}  # with both: without it, then with it
    alone = set()
    compare(setup, ["mcl"], seeds=[3], steps=1, recovery=recovery, particles=20,
            callback=lambda m, s, t, state: alone.add((m, s, state.recovery)))
    assert alone == {("mcl", 3, recovery)}  # without both, mcl runs with the recovery
    assert res.tracks["mcl"][0].particles.tolist() == [40, 40, 40]
    from estimation.maze.compare import run_mcl
    np.testing.assert_array_equal(res.tracks["mcl"][1].poses, run_mcl(setup, res.walks[1], n=40, seed=5).poses)
    assert res.tracks["hmm"][0].beliefs[0].tolist() != [1.0 if k == res.walks[0].cells[0] else 0.0 for k in range(8)]
    tracking = compare(setup, ["ukf", "hmm"], seeds=[3], steps=2, global_=False)
    assert len(tracking.tracks["ukf"]) == 1 and tracking.scores["ukf"][0].converged is not None
    assert tracking.tracks["hmm"][0].beliefs[0].argmax() == tracking.walks[0].cells[0]  # from the known cell
    with pytest.raises(ValueError, match=re.escape("method must be one of mcl, hmm, ukf, got 'pf'")):
        compare(setup, ["pf"], seeds=[0], steps=1)


def test_every_walk_recorded_without_a_limit_and_a_walk_without_tracks(tmp_path):
    from types import SimpleNamespace

    from estimation.record import log_localization, log_walk, read_localization
    lay, walk, mcl, result, setup, cloud = walk_case()
    seeds = []
    recorded(tmp_path, lambda r: seeds.append(log_localization(r, result, setup, record_seeds=None, clouds={},
                                                              summary=[])))
    assert seeds == [[7, 9]]
    bare = SimpleNamespace(seeds=[9], walks=[walk], tracks={"none": []})
    got = read_localization(recorded(tmp_path / "b", lambda r: log_walk(r, bare, 0, setup, None)))
    assert list(got["seeds"]) == [9] and got["seeds"][9]["poses"] == {} and got["summary"] == {}
    np.testing.assert_array_equal(got["seeds"][9]["truth"], walk.poses)


def test_run_mcl_is_the_filter_stepped_by_hand():
    from estimation.maze.compare import run_mcl
    from estimation.maze.mcl import KLD, MCL
    from estimation.maze.problem import MazeSetup, walk
    setup = MazeSetup("grid3x3")
    w = walk(setup, steps=3, seed=2)

    def by_hand(count, init_noise, kld=None, sensor="beam"):
        rng = np.random.default_rng(6)
        init = w.poses[0] + rng.standard_normal((count, 3)) * 0.05 if init_noise else None
        m = MCL(setup.walls, n=count, slip=setup.slip, sensor=setup.sensor(sensor), init=init, kld=kld, seed=rng)
        out = []
        for t in range(4):
            if t:
                m.predict(int(w.actions[t - 1]))
            m.update(w.ranges[t])
            pose, cov = m.estimate()
            out.append((pose, cov, m.n, *m.confidence(pose)))
        return out

    seen = []
    tr = run_mcl(setup, w, n=30, seed=6, callback=lambda t, m: seen.append((t, m.n)))
    want = by_hand(30, False)
    assert tr.method == "mcl" and seen == [(0, 30), (1, 30), (2, 30), (3, 30)] and tr.seconds > 0
    np.testing.assert_array_equal(tr.poses, [p for p, *_ in want])
    np.testing.assert_array_equal(tr.cov, [c for _, c, *_ in want])
    assert tr.particles.tolist() == [30] * 4 and tr.cells.tolist() == [c for *_, c, _ in want]
    np.testing.assert_array_equal(tr.confidence, [p for *_, p in want])
    local = run_mcl(setup, w, n=25, seed=6, global_=False, sensor="likelihood-field")  # a tight cloud at the start
    np.testing.assert_array_equal(local.poses, [p for p, *_ in by_hand(25, True, sensor="likelihood-field")])
    kld = KLD(min_particles=20, max_particles=60)
    assert run_mcl(setup, w, n=None, seed=6, kld=kld).particles[0] <= 60
    np.testing.assert_array_equal(run_mcl(setup, w, n=None, seed=6, kld=kld, global_=False).poses,
                                  [p for p, *_ in by_hand(20, True, kld=kld)])


def test_run_ukf_is_filterpys_ukf_as_documented():
    # the UKF written out from run_ukf's docstring and comments: (x, y, yaw) from the true start, P0 = (5 cm)²,
    # Q = diag(q, q, 0.7 q)², Merwe points α = 1, β = 2, κ = 0, a reading beyond gate · √(σ² + Pxx + Pyy) of its
    # prediction or at max range given variance 1e6, P's eigenvalues clipped at 1e-6
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

    from estimation.maze.compare import run_ukf, wrap
    from estimation.maze.mcl import MotionModel, sample_motion
    from estimation.maze.problem import MazeSetup, walk
    from estimation.maze.range_models import beam_angles
    setup = MazeSetup("grid3x3")
    w = walk(setup, steps=30, seed=0)  # a walk whose sigma points' yaws cross ±π: they must be wrapped
    sigma, gate, q = 0.3, 2.0, 0.1
    angles = beam_angles(w.ranges.shape[1])
    rng = np.random.default_rng(0)

    def fx(x, dt, action=0):
        return sample_motion(np.atleast_2d(x), int(action), rng, walls=setup.walls, slip=0.0,
                             model=MotionModel.exact())[0]

    def hx(x):
        return setup.table.expected(np.full(len(angles), x[0]), np.full(len(angles), x[1]), x[2] + angles)

    def x_mean(s, wm):
        return np.array([wm @ s[:, 0], wm @ s[:, 1], math.atan2(wm @ np.sin(s[:, 2]), wm @ np.cos(s[:, 2]))])

    def res_x(a, b):
        d = np.subtract(a, b)
        d[2] = wrap(d[2])
        return d

    ukf = UnscentedKalmanFilter(3, len(angles), 1.0, hx, fx, MerweScaledSigmaPoints(3, 1.0, 2.0, 0.0, subtract=res_x),
                                x_mean_fn=x_mean, residual_x=res_x)
    ukf.x, ukf.P, ukf.Q = w.poses[0].copy(), np.eye(3) * 0.05 ** 2, np.diag([q, q, 0.7 * q]) ** 2
    poses, covs = [], []
    gated = 0
    for t in range(31):
        if t:
            ukf.predict(action=int(w.actions[t - 1]))
        z = w.ranges[t]
        far = np.abs(z - hx(ukf.x)) > gate * math.sqrt(sigma ** 2 + ukf.P[0, 0] + ukf.P[1, 1])
        gated += int(np.count_nonzero(far | (z >= setup.walls.range_max)))
        ukf.update(z, R=np.diag(np.where(far | (z >= setup.walls.range_max), 1e6, sigma ** 2)))
        ukf.x[2] = wrap(ukf.x[2])
        vals, vecs = np.linalg.eigh(0.5 * (ukf.P + ukf.P.T))
        ukf.P = (vecs * np.maximum(vals, 1e-6)) @ vecs.T
        poses.append(ukf.x.copy())
        covs.append(ukf.P[:2, :2].copy())
    tr = run_ukf(setup, w, sigma=sigma, gate=gate, q=q)
    assert tr.method == "ukf" and tr.seconds > 0
    np.testing.assert_array_equal(tr.poses, poses)  # the same arithmetic, bit for bit
    np.testing.assert_array_equal(tr.cov, covs)
    assert gated > 0  # some readings were gated out
    w = walk(setup, steps=4, seed=1)
    default = run_ukf(setup, w)  # σ 0.2, gate 3, q 0.15
    np.testing.assert_allclose(default.poses, run_ukf(setup, w, sigma=0.2, gate=3.0, q=0.15).poses, rtol=0)
    assert not np.allclose(default.poses, run_ukf(setup, w, sigma=sigma, gate=gate, q=q).poses, rtol=0, atol=1e-9)


def test_the_methods_time_themselves_on_the_clock(monkeypatch):
    from types import SimpleNamespace

    from estimation.maze import compare as mc
    from estimation.maze.problem import MazeSetup, walk
    setup = MazeSetup("grid3x3")
    w = walk(setup, steps=3, seed=2)
    ticks = iter(range(10, 10_000))
    monkeypatch.setattr(mc, "time", SimpleNamespace(perf_counter=lambda: float(next(ticks))))
    # one tick a reading of the clock: MCL reads it before and after each of its 4 steps, 1 s a step
    assert mc.run_mcl(setup, w, n=20, seed=1).seconds == 4.0
    assert mc.run_hmm(setup, w, flip=0.1).seconds == 1.0  # read before and after the whole walk
    assert mc.run_ukf(setup, w).seconds == 1.0


def test_compare_defaults_chooser_sensor_progress(capsys, monkeypatch):
    from estimation.maze.compare import compare, run_ukf
    from estimation.maze.problem import MazeSetup
    setup = MazeSetup("grid3x3")
    res = compare(setup, ["hmm"], seeds=[1])
    assert res.walks[0].steps == 40 and res.global_ is False  # the default walk
    chosen, sensors = [], set()
    res = compare(setup, ["mcl", "ukf"], seeds=[2, 4], steps=2, particles=20, sensor="likelihood-field",
                  chooser=lambda seed: chosen.append(seed) or (lambda t, obs, info: 2),
                  callback=lambda m, s, t, state: sensors.add(type(state.sensor).__name__))
    assert chosen == [2, 4] and res.walks[0].actions.tolist() == [2, 2] and sensors == {"LikelihoodField"}
    # the UKF's σ is the setup's model noise, not run_ukf's default
    np.testing.assert_array_equal(res.tracks["ukf"][0].poses,
                                  run_ukf(setup, res.walks[0], sigma=setup.model_noise["sigma_hit"]).poses)
    assert setup.model_noise["sigma_hit"] != 0.2
    capsys.readouterr()
    monkeypatch.setattr("tqdm.std.tqdm.monitor_interval", 0)
    monkeypatch.setattr("tqdm.std.tqdm._lock", threading.RLock(), raising=False)
    compare(setup, ["hmm"], seeds=[1, 2], steps=1, progress=True)
    err = capsys.readouterr().err
    assert "/2 " in err and "seed/s]" in err and not err.endswith("\n")  # cleared at the end


def test_the_filters_defaults_kwargs_and_timer(monkeypatch):
    from types import SimpleNamespace

    from estimation.cart import compare as cc
    problem, (run,) = cart_case()
    assert cc.make_filter("pf", problem, run).particles.shape == (1000, 2)  # 1000 particles by default
    assert cc.filter_for("apf", problem, run.x0_mean, run.P0).particles.shape == (1000, 2)
    assert cc.run_filter("pf", problem, run, keep_clouds=6).clouds[0][1].shape == (1000, 2)
    plain = cc.run_filter("pf", problem, run, 30)
    rough = cc.run_filter("pf", problem, run, 30, roughening=0.5)  # passed through to the particle filter
    assert not np.array_equal(plain.x, rough.x)
    # the clock read before and after each step's predict + update: one tick each, 12 steps, 12 s
    ticks = iter(range(100, 10_000))
    monkeypatch.setattr(cc, "time", SimpleNamespace(perf_counter=lambda: float(next(ticks))))
    assert cc.run_filter("kf", problem, run).seconds == 12.0


def test_nees_overflow_is_inf_without_a_warning():
    from estimation.cart.compare import nees_steps
    e = np.array([[1e200, 1e200], [1.0, 0.0]])
    P = np.array([np.diag([1e-200, 1e-200]), np.diag([4.0, 1.0])])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # 1e400 · 2 overflows: inf, the filter's claimed certainty, quietly
        assert nees_steps(e, P).tolist() == [math.inf, 0.25]  # 1² / 4
