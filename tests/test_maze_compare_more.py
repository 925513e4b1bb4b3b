"""The localiser harness's wiring (estimation.maze.compare.compare and run_mcl): the defaults it
runs with, what it hands on to the walk and to MCL, and what a global start skips."""

from estimation.maze.compare import compare, run_mcl
from estimation.maze.mcl import KLD
from estimation.maze.problem import MazeSetup, walk


def test_a_global_kld_start_draws_max_particles_and_a_tracking_one_min():
    setup = MazeSetup("grid3x3")
    w = walk(setup, steps=1, seed=0)
    kld = KLD(min_particles=100, max_particles=3000)
    counts = {}
    for global_ in (True, False):
        seen: list[int] = []
        run_mcl(setup, w, n=None, kld=kld, global_=global_, seed=0,
                callback=lambda t, m, seen=seen: seen.append(m.n))
        counts[global_] = seen[0]  # after the start's reading, before any move
    assert counts == {True: 3000, False: 100}


def test_compare_runs_2000_particles_quietly_and_names_its_layout(capsys):
    setup = MazeSetup("grid3x3")
    r = compare(setup, ["mcl"], [0], steps=1)
    assert r.tracks["mcl"][0].particles.tolist() == [2000, 2000]
    assert r.layout == setup.layout
    assert capsys.readouterr().err == ""  # no progress bar unless asked
    compare(setup, ["hmm"], [0], steps=1, progress=True)
    assert "seed" in capsys.readouterr().err


def test_compare_hands_the_kidnap_to_the_walk():
    r = compare(MazeSetup("labyrinth"), ["hmm"], [0], steps=4, kidnap=2)
    assert r.walks[0].kidnap == 2 and r.walks[0].actions[1] == 0  # the kidnap's step is a "stay"


def test_a_global_start_skips_the_ukf_but_not_the_methods_after_it():
    r = compare(MazeSetup("grid3x3"), ["ukf", "hmm"], [0, 1], steps=2, global_=True)
    assert r.tracks["ukf"] == [] and len(r.tracks["hmm"]) == 2
