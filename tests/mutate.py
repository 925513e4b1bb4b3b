"""Mutation testing, one module at a time: ``python tests/mutate.py MODULE [--sample N]``.

mutmut (the ``dev`` extra) mutates one file of this tree and runs the tests that cover it
against each mutant. Its configuration is one ``[tool.mutmut]`` table per project, so each
module is run in a scratch copy of the tree (``$TMPDIR/testbed-mutmut/<module>``) whose
``pyproject.toml`` names that module and its tests (:data:`TESTS`); the checkout itself is
not touched and mutmut's cache stays out of git.

``--sample N`` runs a seeded random sample of N mutants (mutmut runs named mutants) and
reports the kill rate with its 95% Wilson interval: for modules whose full run would take
more than about 20 minutes. The results, module by module, are in ``tests/MUTANTS.md``,
with every survivor's reason.

Example::

    python tests/mutate.py estimation/resampling.py
    python tests/mutate.py estimation/hmm.py --sample 200 --seed 1
    python tests/mutate.py estimation/hmm.py --show     # the survivors' diffs, after a run
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: the tests that cover each module (the files whose names say so, and those that drive it)
TESTS = {
    "sim/range_noise.py": ["tests/test_range_noise.py", "tests/test_ranges.py", "tests/test_range_models.py"],
    "sim/sensors.py": ["tests/test_sensors.py", "tests/test_estimation.py", "tests/test_envs.py", "tests/test_empty_inputs.py"],
    "sim/layouts.py": ["tests/test_layouts.py", "tests/test_inputs.py"],
    "sim/discretize.py": ["tests/test_discretize.py", "tests/test_cart_views.py"],
    "sim/tiles.py": ["tests/test_tiles.py", "tests/test_cart_views.py"],
    "sim/maze_env.py": ["tests/test_envs.py", "tests/test_ranges.py", "tests/test_envs_mutants.py"],
    "sim/cart_env.py": ["tests/test_envs.py", "tests/test_envs_mutants.py"],
    "sim/traveller_env.py": ["tests/test_envs.py", "tests/test_envs_mutants.py"],
    "sim/worlds.py": ["tests/test_envs.py", "tests/test_layouts.py", "tests/test_envs_mutants.py"],
    "sim/maze_model.py": ["tests/test_envs.py", "tests/test_hmm.py", "tests/test_maze_model_mutants.py"],
    "sim/render.py": ["tests/test_envs.py", "tests/test_render_mutants.py"],
    "sim/video.py": ["tests/test_video.py", "tests/test_record_video.py", "tests/test_render_mutants.py",
                     "tests/test_video_mutants.py"],
    "sim/drawing.py": ["tests/test_video.py", "tests/test_render_mutants.py"],
    "sim/recording/reader.py": ["tests/test_recording.py", "tests/test_export.py", "tests/test_recording_mutants.py"],
    "sim/recording/writer.py": ["tests/test_recording.py", "tests/test_recording_mutants.py"],
    "sim/recording/diff.py": ["tests/test_diff.py", "tests/test_recording.py", "tests/test_verify.py",
                              "tests/test_recording_mutants.py"],
    "sim/recording/wrapper.py": ["tests/test_recording.py", "tests/test_recording_mutants.py"],
    "sim/recording/scene.py": ["tests/test_recording.py", "tests/test_recording_mutants.py"],
    "sim/recording/provenance.py": ["tests/test_diff.py", "tests/test_recording.py", "tests/test_cli.py"],
    "learning/agents.py": ["tests/test_learning.py", "tests/test_inputs.py", "tests/test_agents.py"],
    "learning/policies.py": ["tests/test_learning.py", "tests/test_policies.py",
                             "tests/test_train.py::test_nan_action_values_are_refused_by_greedy_and_softmax_choices"],
    "learning/traces.py": ["tests/test_traces.py"],
    # not test_train.py's progress-bar test: it draws with tqdm's class-wide lock, and mutmut's workers, forked
    # from the process that ran it, hung on the mutants of the bar's line (test_train_mutants.py draws one safely)
    "learning/train.py": ["tests/test_learning.py", "tests/test_train_mutants.py"] + [
        f"tests/test_train.py::test_{name}" for name in (
            "train_passes_the_agent_each_step_by_hand", "max_steps_cuts_an_episode_as_truncation",
            "a_q_learner_on_the_script", "zero_episodes_and_the_refusals",
            "evaluate_breaks_ties_with_its_own_seed_and_honours_the_mask", "evaluate_statistics_by_hand",
            "evaluate_max_steps_and_a_custom_success", "train_seeds_band_by_hand",
            "a_diverged_estimate_is_named_with_its_episode_and_step")],
    "learning/planning.py": ["tests/test_learning.py", "tests/test_hmm.py", "tests/test_mcmc.py", "tests/test_empty_inputs.py",
                             "tests/test_pomdp.py"],
    "learning/mc_eval.py": ["tests/test_mc_eval.py", "tests/test_learning.py", "tests/test_mcmc.py", "tests/test_train.py"],
    "learning/belief_policies.py": ["tests/test_pomdp.py", "tests/test_navigate.py"],
    "learning/record.py": ["tests/test_recording.py", "tests/test_verify.py", "tests/test_learning_record_mutants.py"],
    "learning/linear.py": ["tests/test_tiles.py", "tests/test_linear_agents.py"],
    "learning/pomdp_file.py": ["tests/test_pomdp.py", "tests/test_pomdp_file.py"],
    "learning/pomdp.py": ["tests/test_pomdp.py", "tests/test_pomdp_model.py", "tests/test_active_localisation.py"],
    "learning/pbvi.py": ["tests/test_pbvi.py", "tests/test_pomdp.py::test_pbvi_on_tiger_is_within_1_percent_of_sarsops_value",
                         "tests/test_pomdp.py::test_pbvi_never_exceeds_the_mdp_and_improves_on_the_blind_bound",
                         "tests/test_pomdp.py::test_alpha_policy_values_are_each_actions_best_vector",
                         "tests/test_pomdp.py::test_pbvis_later_rounds_find_the_beliefs_two_random_ones_miss_on_tiger"],
    "estimation/resampling.py": ["tests/test_resampling.py", "tests/test_estimation.py"],
    "estimation/particle_filter.py": ["tests/test_estimation.py", "tests/test_filters.py", "tests/test_pf_ancestry.py",
                                      "tests/test_particle_filter.py", "tests/test_inputs.py", "tests/test_behaviour.py",
                                      "tests/test_empty_inputs.py::test_particle_filter_needs_particles_and_dimensions"],
    "estimation/filters.py": ["tests/test_filters.py", "tests/test_estimation.py", "tests/test_pf_ancestry.py",
                              "tests/test_empty_inputs.py::test_cart_particle_filter_names_its_count",
                              "tests/test_empty_inputs.py::test_filter_inputs_and_innovations_refuse_empty_arrays"],
    "estimation/smoothing.py": ["tests/test_smoothing.py", "tests/test_pf_ancestry.py", "tests/test_empty_inputs.py"],
    "estimation/hmm.py": ["tests/test_hmm.py", "tests/test_last_mutants.py"],
    "estimation/mcmc.py": ["tests/test_mcmc.py"],
    "estimation/cart/scenarios.py": ["tests/test_cart_scenarios.py", "tests/test_light_imports.py"],
    "estimation/cart/model.py": ["tests/test_estimation.py", "tests/test_filters.py", "tests/test_cart_mutants.py"],
    # not test_estimation.py's 21 s 1/sqrt(N) study of the PF: its statistics are the filters', not the harness's
    "estimation/cart/compare.py": ["tests/test_estimation.py", "tests/test_smoothing.py", "tests/test_estimation_mutants.py",
                                   "--deselect=tests/test_estimation.py::test_scenario_a_pf_approaches_kf_as_one_over_sqrt_n"],
    "estimation/cart/sysid.py": ["tests/test_mcmc.py", "tests/test_cart_mutants.py"],
    "estimation/cart/closed_loop.py": ["tests/test_control.py", "tests/test_cart_mutants.py"],
    "estimation/cart/control.py": ["tests/test_control.py", "tests/test_cart_mutants.py"],
    "estimation/maze/mcl.py": ["tests/test_mcl.py", "tests/test_active_localisation.py", "tests/test_mcl_mutants.py",
                               "tests/test_last_mutants.py", "tests/test_mcl_slides.py", "tests/test_mcl_compass.py",
                               "tests/test_mcl_more_mutants.py", "tests/test_mcl_kld_bins.py"],
    "estimation/maze/active.py": ["tests/test_active_localisation.py", "tests/test_mcl_compass.py"],
    "estimation/maze/compass.py": ["tests/test_compass.py", "tests/test_mcl_compass.py"],
    "estimation/maze/range_models.py": ["tests/test_range_models.py", "tests/test_range_models_mutants.py",
                                        "tests/test_last_mutants.py"],
    "estimation/maze/compare.py": ["tests/test_maze_compare.py", "tests/test_estimation_mutants.py",
                                   "tests/test_mcl_compass.py", "tests/test_maze_compare_more.py"],
    "estimation/maze/problem.py": ["tests/test_maze_compare.py", "tests/test_interrupt.py",
                                   "tests/test_maze_problem_mutants.py", "tests/test_mcl_compass.py"],
    "estimation/maze/localize.py": ["tests/test_hmm.py", "tests/test_estimation_mutants.py"],
    "estimation/record.py": ["tests/test_verify.py", "tests/test_export.py", "tests/test_estimation_mutants.py"],
    # the packages' __init__ modules: their re-exports, lazy names and light imports
    "sim/__init__.py": ["tests/test_init_mutants.py", "tests/test_light_imports.py", "tests/test_layering.py"],
    "sim/recording/__init__.py": ["tests/test_init_mutants.py", "tests/test_light_imports.py", "tests/test_layering.py"],
    "learning/__init__.py": ["tests/test_init_mutants.py", "tests/test_light_imports.py", "tests/test_layering.py"],
    "estimation/__init__.py": ["tests/test_init_mutants.py", "tests/test_light_imports.py", "tests/test_layering.py"],
    "estimation/cart/__init__.py": ["tests/test_init_mutants.py", "tests/test_light_imports.py", "tests/test_layering.py"],
    "estimation/maze/__init__.py": ["tests/test_init_mutants.py", "tests/test_light_imports.py", "tests/test_layering.py"],
    "testbed/config.py": ["tests/test_inputs.py", "tests/test_option_ranges.py", "tests/test_config_mutants.py"],
    "testbed/sweep/__init__.py": ["tests/test_sweep.py", "tests/test_init_mutants.py"],
    "testbed/sweep/spec.py": ["tests/test_sweep.py", "tests/test_sweep_mutants.py"],
    "testbed/sweep/grid.py": ["tests/test_sweep.py", "tests/test_sweep_mutants.py"],
    "testbed/sweep/metrics.py": ["tests/test_sweep.py", "tests/test_sweep_summary_mutants.py"],
    "testbed/sweep/store.py": ["tests/test_sweep.py", "tests/test_sweep_mutants.py"],
    "testbed/sweep/aggregate.py": ["tests/test_sweep.py", "tests/test_sweep_mutants.py"],
    "testbed/sweep/summary.py": ["tests/test_sweep.py", "tests/test_sweep_summary_mutants.py"],
    "testbed/sweep/backends.py": ["tests/test_sweep.py", "tests/test_sweep_backends.py", "tests/test_backends_mutants.py"],
    "testbed/interrupt.py": ["tests/test_interrupt.py", "tests/test_interrupt_unit.py",
                            "tests/test_cli.py::test_interrupted_learn_keeps_recording_and_agent"],
    "testbed/record_video.py": ["tests/test_record_video.py", "tests/test_video.py"],
}

#: mutmut's process_isolation for modules whose tests are not fork-safe: mutmut forks each mutant's
#: run from its main process, which has run the suite (rerun's threads, the renderer's pipes); a
#: test that records and renders there hangs until mutmut times it out, a spurious "timeout"
ISOLATION = {"testbed/record_video.py": "forkserver", "testbed/sweep/backends.py": "forkserver",
             **{f"testbed/sweep/{m}.py": "forkserver" for m in (
                                                      "__init__", "spec", "grid", "aggregate", "store", "metrics", "summary")}}
# the envs' survivors reach the render and AsyncVectorEnv tests, which hang in a forked worker
ISOLATION.update({m: "forkserver" for m in ("sim/worlds.py", "sim/cart_env.py", "sim/maze_env.py")})
# GL contexts are not fork-safe: forked workers timed out on mutants that plainly do not loop
ISOLATION.update({m: "forkserver" for m in ("sim/render.py", "sim/drawing.py", "sim/video.py")})

COPY = ["sim", "learning", "estimation", "testbed", "models", "tests", "pyproject.toml"]


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The 95% Wilson score interval of a proportion k / n."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return centre - half, centre + half


def scratch(module: str, tests: list[str]) -> Path:
    """A copy of the tree set up to mutate ``module`` alone, its mutmut cache kept between runs."""
    work = Path(os.environ.get("TMPDIR", tempfile.gettempdir())) / "testbed-mutmut" / module.replace("/", "__")
    work.mkdir(parents=True, exist_ok=True)
    for name in COPY:
        src, dst = ROOT / name, work / name
        if src.is_dir():
            shutil.copytree(src, dst, dirs_exist_ok=True, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(src, dst)
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    base = data.get("tool", {}).get("mutmut", {})
    text = re.sub(r"^\[tool\.mutmut\]\n(?:(?!\[).*\n?)*", "", (ROOT / "pyproject.toml").read_text(), flags=re.M)
    conf = {**base, "source_paths": [module.split("/")[0] + "/"], "only_mutate": [module],
            "pytest_add_cli_args_test_selection": tests,
            "also_copy": [n for n in COPY if n not in ("tests", "pyproject.toml")]}
    if module in ISOLATION:
        conf["process_isolation"] = ISOLATION[module]
    text += "\n[tool.mutmut]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in conf.items())
    (work / "pyproject.toml").write_text(text)
    return work


def mutants_of(work: Path) -> dict[str, str]:
    """``{mutant name: status}`` as mutmut last left them."""
    out = subprocess.run(["mutmut", "results", "--all", "true"], cwd=work, capture_output=True, text=True)
    res = {}
    for line in out.stdout.splitlines():
        name, sep, status = line.strip().rpartition(": ")
        if sep:
            res[name] = status
    return res


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("module", help="a file of the tree, e.g. estimation/resampling.py")
    p.add_argument("--tests", nargs="+", help="test files (default: the module's in TESTS)")
    p.add_argument("--sample", type=int, default=None, help="run a seeded random sample of this many mutants")
    p.add_argument("--seed", type=int, default=0, help="the sample's seed")
    p.add_argument("--match", default=None, help="run only the mutants whose names match this regular expression "
                   "(mutmut names them MODULE.x_FUNCTION__mutmut_N, methods xǁCLASSǁMETHOD__mutmut_N)")
    p.add_argument("--max-children", type=int, default=2)
    p.add_argument("--show", action="store_true", help="print each survivor's diff and stop")
    p.add_argument("--verbose", action="store_true", help="show mutmut's own progress")
    args = p.parse_args(argv)
    tests = args.tests or TESTS.get(args.module)
    if not tests:
        p.error(f"no tests known for {args.module}: give --tests")
    work = scratch(args.module, tests)
    if args.show:
        for name, status in mutants_of(work).items():
            if status == "survived":
                print(subprocess.run(["mutmut", "show", name], cwd=work, capture_output=True, text=True).stdout)
        return 0
    names: list[str] = []
    if args.sample or args.match:
        # generate the mutants (and check the clean run) without running them: an empty name list
        # runs all, so ask for one that does not exist and read the list mutmut then wrote
        subprocess.run(["mutmut", "run", "--max-children", str(args.max_children), "none.__nothing__"], cwd=work,
                       capture_output=True, text=True)
        every = sorted(mutants_of(work))
        if args.match:
            every = [m for m in every if re.search(args.match, m)]
            if not every:
                p.error(f"--match {args.match!r}: no mutant of {args.module} matches")
        names = sorted(random.Random(args.seed).sample(every, min(args.sample, len(every)))) if args.sample else every
    run = subprocess.run(["mutmut", "run", "--max-children", str(args.max_children), *names], cwd=work,
                         stdout=None if args.verbose else subprocess.DEVNULL)
    if run.returncode not in (0, 1):
        return run.returncode
    results = mutants_of(work)
    if names:
        results = {k: v for k, v in results.items() if k in set(names)}
    counts: dict[str, int] = {}
    for status in results.values():
        counts[status] = counts.get(status, 0) + 1
    killed = counts.get("killed", 0) + counts.get("timeout", 0)
    ran = sum(v for k, v in counts.items() if k in ("killed", "timeout", "survived"))
    lo, hi = wilson(killed, ran)
    print(json.dumps({"module": args.module, "mutants": len(results), **counts,
                      "kill_rate": round(killed / ran, 4) if ran else None,
                      "ci95": [round(lo, 4), round(hi, 4)] if args.sample else None}))
    for name, status in sorted(results.items()):
        if status == "survived":
            print("survived:", name)
    return 0


if __name__ == "__main__":
    sys.exit(main())
