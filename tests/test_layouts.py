from pathlib import Path

import numpy as np
import pytest

from sim.layouts import EAST, NORTH, SOUTH, WEST, generate_maze, load_layout, parse_layout, shipped_layouts


def test_shipped_layouts_are_found_and_parse():
    names = shipped_layouts()
    assert {"old_town", "grid3x3", "labyrinth"} <= set(names)
    for name in names:
        lay = load_layout(name)
        assert lay.start not in lay.goals
        assert lay.start in lay.distances_to_goal()


def test_old_town_has_exactly_the_seven_doors():
    lay = load_layout("old_town")
    assert set(lay.squares()) == set("ABCDEF")
    assert lay.doors() == {("A", "B"), ("B", "C"), ("B", "D"), ("C", "D"), ("C", "F"), ("D", "E"), ("E", "F")}
    assert {lay.square_of(g) for g in lay.goals} == {"F"}
    assert lay.square_of(lay.start) == "A"


def test_grid3x3_obstacle_centre_start_and_goal_in_opposite_corners():
    lay = load_layout("grid3x3")
    assert (lay.rows, lay.cols) == (3, 3)
    assert not lay.is_free((1, 1))
    assert lay.start == (0, 0) and lay.goals == {(2, 2)}
    assert lay.n_free == 8


def test_labyrinth_is_at_least_9x9():
    lay = load_layout("labyrinth")
    assert lay.rows >= 9 and lay.cols >= 9


@pytest.mark.parametrize("rows,cols,seed", [(1, 2, 0), (3, 4, 1), (7, 9, 2), (12, 5, 3)])
def test_random_mazes_are_perfect_and_solvable(rows, cols, seed):
    lay = load_layout(f"random:{rows}x{cols}:{seed}")
    assert (lay.rows, lay.cols) == (2 * rows + 1, 2 * cols + 1)
    dist = lay.distances_to_goal()
    assert set(dist) == set(lay.free_cells)  # every free cell connects to the goal
    edges = sum(len(lay.neighbours(c)) for c in lay.free_cells) // 2
    assert edges == lay.n_free - 1  # a tree: exactly one path between any two cells


def test_random_maze_is_seeded():
    assert generate_maze(6, 6, 4) == generate_maze(6, 6, 4)
    assert generate_maze(6, 6, 4) != generate_maze(6, 6, 5)


def test_cell_world_round_trip_and_neighbours():
    lay = load_layout("grid3x3")
    for cell in lay.free_cells:
        x, y = lay.cell_to_world(cell)
        assert lay.world_to_cell(x, y) == cell
        assert lay.world_to_cell(x + 0.49, y - 0.49) == cell
    assert lay.cell_to_world((0, 0)) == (0.5, 2.5)  # north-west corner: row 0 is the top
    assert lay.neighbours((0, 0)) == {EAST: (0, 1), SOUTH: (1, 0)}
    assert lay.neighbours((0, 1)) == {EAST: (0, 2), WEST: (0, 0)}
    assert NORTH not in lay.neighbours((0, 2))


def test_text_round_trip():
    lay = load_layout("old_town")
    again = parse_layout(lay.to_text())
    assert again.grid == lay.grid and again.start == lay.start and again.goals == lay.goals


@pytest.mark.parametrize("text,words", [
    ("S..\n.x.\n..G", ["row 1", "column 1", "'x'"]),
    ("S..\n..\n..G", ["row 1", "ragged"]),
    ("...\n...\n..G", ["no start"]),
    ("S..\n...\n...", ["no goal"]),
    ("S.#\n.#.\n#.G", ["unreachable", "row 2, column 2"]),
    ("S.G\n.S.", ["more than one start", "row 0, column 0", "row 1, column 1"]),
])
def test_bad_layouts_name_row_and_column(text, words):
    with pytest.raises(ValueError) as err:
        parse_layout(text)
    for w in words:
        assert w in str(err.value)


def test_bad_layout_file_names_file_and_line(tmp_path):
    path = tmp_path / "bad.txt"
    path.write_text("; comment\nname: bad\nS..\n.?.\n..G\n")
    with pytest.raises(ValueError, match=r"bad.txt: line 4, row 1, column 1: unknown character '\?'"):
        load_layout(str(path))


def test_unknown_layout_name():
    with pytest.raises(ValueError, match="neither a shipped layout"):
        load_layout("no_such_maze")
    with pytest.raises(ValueError, match="random:RxC:SEED"):
        load_layout("random:3by3")


def test_layout_header_goal_names_a_square():
    with pytest.raises(ValueError, match="goal: 'Z' names no square"):
        parse_layout("goal: Z\nS.A\n...")
    assert np.all([c in parse_layout("goal: A\nS.A\n...").goals for c in [(0, 2)]])


def test_shipped_files_are_found_where_the_package_is():
    import sim
    from sim.layouts import models_dir
    root = models_dir()
    assert (root / "cart.xml").is_file() and (root / "mazes" / "old_town.txt").is_file()
    installed = "site-packages" in str(Path(sim.__file__))
    assert (root.parent.name == "sim") == installed  # installed: sim/models; a checkout: ./models
