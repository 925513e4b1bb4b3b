"""Maze layouts (sim.layouts): the shipped and random mazes, the grid's geometry worked by hand
(edges, wrap-arounds, cell sizes other than 1), named squares and their doors, the text round
trip, the parser's errors with their line, row and column, and where ``load_layout`` looks."""

import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.layouts import (EAST, HEADINGS, MOVES, NORTH, SOUTH, STAY, WEST, Layout, generate_maze, left_of,
                         load_layout, parse_layout, right_of, shipped_layouts)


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


# ---- the grid's geometry, worked by hand ------------------------------------------------------


def test_turns_wrap_around_the_compass():
    assert [left_of(a) for a in (STAY, NORTH, EAST, SOUTH, WEST)] == [STAY, WEST, NORTH, EAST, SOUTH]
    assert [right_of(a) for a in (STAY, NORTH, EAST, SOUTH, WEST)] == [STAY, EAST, SOUTH, WEST, NORTH]
    assert HEADINGS == (None, math.pi / 2, 0.0, -math.pi / 2, math.pi)
    assert MOVES[NORTH] == (-1, 0) and MOVES[EAST] == (0, 1)  # north is up the text: row - 1


def test_is_free_at_the_edges_of_the_grid():
    lay = load_layout("grid3x3")
    # -1 must not wrap round to the last row or column
    assert [lay.is_free(c) for c in [(0, 0), (2, 2), (1, 1), (-1, 0), (0, -1), (3, 0), (0, 3)]] == \
        [True, True, False, False, False, False, False]
    assert lay.step([0, 0], NORTH) == (0, 0) and lay.step((0, 0), WEST) == (0, 0)  # off the grid: stays
    assert lay.step((0, 1), SOUTH) == (0, 1) and lay.step((0, 1), STAY) == (0, 1)  # into the wall: stays
    assert lay.step((0, 1), EAST) == (0, 2)
    assert lay.neighbours([2, 1]) == {EAST: (2, 2), WEST: (2, 0)}


def test_free_cells_are_indexed_row_major():
    lay = parse_layout("S.#\n#.G")
    assert lay.free_cells == [(0, 0), (0, 1), (1, 1), (1, 2)] and lay.n_free == 4
    assert lay.cell_index([1, 1]) == 2 and lay.cell_index((1, 2)) == 3
    with pytest.raises(KeyError):
        lay.cell_index((0, 2))


def test_world_coordinates_with_half_metre_cells():
    lay = load_layout("grid3x3", cell_size=0.5)
    assert lay.cell_size == 0.5
    assert lay.cell_to_world((0, 0)) == (0.25, 1.25) and lay.cell_to_world((2, 1)) == (0.75, 0.25)
    assert lay.world_to_cell(0.25, 1.25) == (0, 0)
    assert lay.world_to_cell(1.49, 0.01) == (2, 2) and lay.world_to_cell(0.5, 1.0) == (0, 1)  # edges: the cell east / south


def test_squares_in_letter_order_and_their_doors():
    # B comes first in the text; every way from B to D crosses C or A: no door B-D
    lay = parse_layout("goal: D\nB..CC.D\n#.####.\nS.A....")
    assert list(lay.squares()) == ["A", "B", "C", "D"]
    assert lay.squares()["C"] == [(0, 3), (0, 4)]
    assert lay.square_of((0, 0)) == "B" and lay.square_of((0, 1)) is None and lay.square_of((1, 0)) is None
    assert lay.square_of((2, 0)) is None  # S is the start, not a square
    assert lay.doors() == {("A", "B"), ("A", "C"), ("B", "C"), ("C", "D"), ("A", "D")}
    assert parse_layout("start: A\ngoal: B\nAB").doors() == {("A", "B")}  # touching squares share a door


def test_distances_to_the_nearest_goal():
    lay = load_layout("grid3x3")  # round the central obstacle
    assert lay.distances_to_goal() == {(2, 2): 0, (1, 2): 1, (2, 1): 1, (0, 2): 2, (2, 0): 2, (0, 1): 3, (1, 0): 3,
                                       (0, 0): 4}
    two = parse_layout("G..S.G")
    assert [two.distances_to_goal()[(0, c)] for c in range(6)] == [0, 1, 2, 2, 1, 0]


# ---- text round trips -------------------------------------------------------------------------


@pytest.mark.parametrize("spec", ["grid3x3", "old_town", "labyrinth", "random:2x3:7"])
def test_to_text_reads_back_to_an_equal_layout(spec):
    # grid3x3 draws its S: the text must draw it too (it wrote 'start: S', which parse_layout refuses)
    lay = load_layout(spec)
    again = parse_layout(lay.to_text())
    assert again == lay and again.to_text() == lay.to_text()


def test_to_text_of_a_hand_built_layout_draws_start_and_goals():
    lay = Layout("hand", ("...", ".#A"), start=(0, 0), goals=frozenset({(0, 2), (1, 0)}))
    assert lay.to_text() == "name: hand\nS.G\nG#A\n"
    named = Layout("named", ("A..", ".#F"), start=(0, 0), goals=frozenset({(1, 2)}))
    assert named.to_text() == "name: named\nstart: A\ngoal: F\nA..\n.#F\n"
    assert parse_layout(named.to_text()) == named


@settings(max_examples=20, deadline=None)
@given(rows=st.integers(1, 4), cols=st.integers(1, 4), seed=st.integers(0, 2**31), letters=st.data())
def test_random_layouts_with_named_squares_round_trip(rows, cols, seed, letters):
    if rows * cols < 2:
        cols = 2
    grid = [list(row) for row in generate_maze(rows, cols, seed).splitlines()[1:]]
    rooms = [(2 * r + 1, 2 * c + 1) for r in range(rows) for c in range(cols)][1:-1]  # not the start or the goal
    for r, c in rooms:
        grid[r][c] = letters.draw(st.sampled_from(".ABZ"), label=f"room {r},{c}")
    text = "name: law\n" + "\n".join("".join(row) for row in grid) + "\n"
    lay = parse_layout(text)
    assert parse_layout(lay.to_text()) == lay
    assert lay.to_text() == text  # a parsed layout writes back its own text


# ---- parsing: headers, comments and the errors' places ---------------------------------------


def test_every_capital_but_s_and_g_names_a_square():
    lay = parse_layout("S.Z\nA.G")
    assert lay.squares() == {"A": [(1, 0)], "Z": [(0, 2)]} and lay.cell_size == 1.0
    with pytest.raises(ValueError, match=r"^<layout>: line 1, row 0, column 2: unknown character 'z' \(allowed: '#' "
                                         r"wall, '\.' free, 'S' start, 'G' goal, 'A'-'Z' named square\)$"):
        parse_layout("S.z\n..G")


def test_a_drawn_goal_and_a_goal_header_add_up():
    assert parse_layout("goal: A\nS.A\n..G").goals == {(0, 2), (1, 2)}


def test_headers_comments_and_blank_lines():
    text = "\n; a comment\n  ; an indented one\n  name :  tiny  \n\nS.G   \n...\n"  # trailing spaces: not cells
    lay = parse_layout(text, cell_size=2.0)
    assert (lay.name, lay.grid, lay.start, lay.goals, lay.cell_size) == ("tiny", ("S.G", "..."), (0, 0), {(0, 2)}, 2.0)
    assert parse_layout(text, name="given").name == "given"
    assert parse_layout("S.G").name == "layout"


def test_header_start_and_goal_name_squares():
    lay = parse_layout("start: A\ngoal: F\n.AA\nF.F")
    assert lay.start == (0, 1)  # the first cell of A, row-major
    assert lay.goals == {(1, 0), (1, 2)}  # every cell of F
    assert lay.square_of(lay.start) == "A"


@pytest.mark.parametrize("text,message", [
    ("size: 3\nS.G", "<layout>: line 1: unknown header key 'size' (allowed: name, start, goal)"),
    ("S.G\nname: x", "<layout>: line 2, row 1: ragged row of length 7, expected 3 like row 0"),  # a header after the grid
    ("name: x\n; nothing\n", "<layout>: the layout has no grid rows"),
    ("\n; c\nS..\n.x.\n..G", "<layout>: line 4, row 1, column 1: unknown character 'x'"),
    ("start: AB\nA.G", "<layout>: line 1: start: 'AB' must be the letter of a named square"),
    ("name: n\nstart: S\nS.G", "<layout>: line 2: start: 'S' must be the letter of a named square"),
    ("goal: G\nS.G", "<layout>: line 1: goal: 'G' must be the letter of a named square"),
    ("goal: 1\nS.G", "<layout>: line 1: goal: '1' must be the letter of a named square"),
    ("start: A\nS.A\n..G", "<layout>: more than one start: row 0, column 0 and row 0, column 2"),
    ("S.S\n.S.\n..G", "<layout>: more than one start: row 0, column 0 and row 0, column 2"),  # the first two of three
    ("start: A\ngoal: A\n..A", "<layout>: row 0, column 2: the start is a goal cell"),
    ("start: a\nS.G", "<layout>: line 1: start: 'a' must be the letter of a named square ('A'-'Z', not S or G: draw "
                       "those in the grid instead)"),
    ("size: 3\nS.G", "<layout>: line 1: unknown header key 'size' (allowed: name, start, goal)"),
    (".S#G", "<layout>: unreachable goal: no path from the start at row 0, column 1 to the goal at row 0, column 3"),
    ("S#G\n###\nG..", "<layout>: unreachable goal: no path from the start at row 0, column 0 to the goal at row 0, "
                      "column 2"),  # the first goal, row-major
    ("S..\n...", "<layout>: no goal: draw a 'G' cell or add a 'goal: X' header"),
    ("...\n..G", "<layout>: no start: draw one 'S' cell or add a 'start: X' header"),
])
def test_parse_errors_say_where(text, message):
    with pytest.raises(ValueError) as err:
        parse_layout(text)
    assert str(err.value).startswith(message)


@pytest.mark.parametrize("grid", [(), ("",), ("S.", "S")])
def test_a_hand_built_layout_needs_a_rectangular_grid(grid):
    with pytest.raises(ValueError, match="grid must be a non-empty tuple of rows of one non-zero length"):
        Layout("x", grid, (0, 0), frozenset({(0, 1)}))


# ---- random mazes -----------------------------------------------------------------------------


def test_the_smallest_random_maze_by_hand():
    # one row of two rooms: a single corridor, whatever the seed
    assert generate_maze(1, 2, 5) == "name: random:1x2:5\n#####\n#S.G#\n#####\n"
    assert generate_maze(2, 1, 0) == "name: random:2x1:0\n###\n#S#\n#.#\n#G#\n###\n"


@pytest.mark.parametrize("rows,cols", [(1, 1), (0, 5), (5, 0), (-1, -3)])
def test_random_maze_sizes_below_two_rooms_are_refused(rows, cols):
    with pytest.raises(ValueError, match=rf"random maze size must be at least 1x2 rooms .*, got {rows}x{cols}"):
        generate_maze(rows, cols, 0)


@pytest.mark.parametrize("rows,cols,seed", [(2, 2, 0), (3, 5, 1), (4, 4, 9)])
def test_random_mazes_open_every_room(rows, cols, seed):
    lay = load_layout(f"random:{rows}x{cols}:{seed}")
    assert lay.name == f"random:{rows}x{cols}:{seed}"
    assert lay.start == (1, 1) and lay.goals == {(2 * rows - 1, 2 * cols - 1)}
    assert all(lay.is_free((2 * r + 1, 2 * c + 1)) for r in range(rows) for c in range(cols))
    assert lay.n_free == 2 * rows * cols - 1  # the rooms and the passages of a spanning tree
    assert all(ch == "#" for ch in lay.grid[0] + lay.grid[-1])  # the outer wall is closed


# ---- loading ----------------------------------------------------------------------------------


def test_load_layout_takes_a_layout_text_or_a_file(tmp_path):
    lay = load_layout("grid3x3")
    assert load_layout(lay) is lay
    assert load_layout("S.G\n", cell_size=0.5) == parse_layout("S.G", cell_size=0.5)
    with pytest.raises(ValueError, match=r"^<layout text>: line 1, row 0, column 1: unknown character 'x'"):
        load_layout("Sx.G\n")
    path = tmp_path / "mine.txt"
    path.write_text("name: other\nS.G\n")
    got = load_layout(str(path), cell_size=2.0)
    assert (got.name, got.cell_size) == ("mine", 2.0)  # the file's name wins over its header
    with pytest.raises(ValueError, match="layout must be a string .*, got int"):
        load_layout(3)


def test_layout_files_are_utf8_whatever_the_locale(tmp_path, monkeypatch):
    import io
    path = tmp_path / "cafe.txt"
    path.write_text("; the café on the corner\nS.G\n", encoding="utf-8")
    default = io.text_encoding
    monkeypatch.setattr(io, "text_encoding", lambda enc, *a: default(enc, *a) if enc else "ascii")  # an ASCII locale
    assert load_layout(str(path)).grid == ("S.G",)


def test_a_file_that_is_not_utf8(tmp_path):
    path = tmp_path / "maze.txt"
    path.write_bytes(b"S.G\n\xff\n")
    with pytest.raises(ValueError, match=rf"^{re.escape(str(path))}: not a text layout file \(byte 4 is not UTF-8\)$"):
        load_layout(str(path))


def test_shipped_layouts_are_looked_up_by_name(tmp_path, monkeypatch):
    import sim.layouts
    assert shipped_layouts() == sorted(shipped_layouts())
    (tmp_path / "mazes").mkdir()
    (tmp_path / "mazes" / "plaza.txt").write_text("name: square\nS.G\n")
    (tmp_path / "mazes" / "broken.txt").write_text("S.G\n.x.\n")
    monkeypatch.setattr(sim.layouts, "models_dir", lambda: tmp_path)
    assert shipped_layouts() == ["broken", "plaza"]
    plaza = load_layout("plaza", cell_size=3.0)
    assert (plaza.name, plaza.cell_size) == ("plaza", 3.0)  # the shipped name, not the header's
    with pytest.raises(ValueError, match=r"^models/mazes/broken.txt: line 2, row 1, column 1"):
        load_layout("broken")
    with pytest.raises(ValueError, match=r"^layout 'nowhere' is neither a shipped layout \(broken, plaza\), a file"):
        load_layout("nowhere")


def test_random_specs_and_their_limits(monkeypatch):
    import sim.layouts
    lay = load_layout("random:2x2:3", cell_size=0.5)
    assert lay.cell_size == 0.5 and lay == parse_layout(generate_maze(2, 2, 3), cell_size=0.5)
    with pytest.raises(ValueError, match=r"^layout 'random:2x2:-1': the seed must be a non-negative integer, got -1$"):
        load_layout("random:2x2:-1")
    assert load_layout("random:2x2:0").name == "random:2x2:0"  # seed 0 is allowed
    with monkeypatch.context() as m:
        m.setattr(sim.layouts, "MAX_RANDOM_ROOMS", 6)  # the edge, without building a huge maze
        assert load_layout("random:2x3:0").n_free == 11
        with pytest.raises(ValueError, match="at most 6 rooms"):
            load_layout("random:1x7:0")
    with pytest.raises(ValueError, match=r"^layout 'random:1x250002:0': 1x250002 rooms; at most 250000 rooms in all$"):
        load_layout("random:1x250002:0")
    with pytest.raises(ValueError, match=r"^layout 'random:2x2': random layouts are written 'random:RxC:SEED', "
                                         r"e\.g\. 'random:7x9:0'$"):
        load_layout("random:2x2")


def test_random_mazes_are_the_same_for_a_seed_everywhere():
    # a Q-table or a recording names its maze "random:RxC:SEED": the name must rebuild this very grid
    assert generate_maze(3, 3, 0) == ("name: random:3x3:0\n#######\n#S#...#\n#.#.#.#\n#.#.#.#\n#.###.#\n#....G#\n"
                                      "#######\n")
    assert generate_maze(2, 4, 1) == "name: random:2x4:1\n#########\n#S..#...#\n###.###.#\n#......G#\n#########\n"


def test_points_beyond_the_grid_are_in_no_cell():
    lay = load_layout("grid3x3")
    assert lay.world_to_cell(-0.25, -0.25) == (3, -1)  # south-west of the corner, not folded into (2, 0)
    assert lay.world_to_cell(3.25, 3.25) == (-1, 3)
    assert not lay.is_free(lay.world_to_cell(-0.25, -0.25))


def test_models_dir_is_the_package_data_or_the_checkouts_folder(monkeypatch, tmp_path):
    import sim.layouts
    asked = []

    def files(name):
        asked.append(name)
        return tmp_path

    monkeypatch.setattr(sim.layouts.resources, "files", files)
    assert sim.layouts.models_dir() == tmp_path and asked == ["sim.models"]

    def missing(name):
        raise ModuleNotFoundError(name)

    monkeypatch.setattr(sim.layouts.resources, "files", missing)  # no sim.models package: the checkout's models/
    assert sim.layouts.models_dir() == Path(sim.layouts.__file__).resolve().parent.parent / "models"
