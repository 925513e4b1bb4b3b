"""Maze layouts: text grids with one character per cell.

Overview
--------
A layout is plain text. Optional header lines ``key: value`` come first, then
the grid, one row per line, north at the top::

    name: tiny
    S..
    .#.
    ..G

Alphabet
    ``#`` wall · ``.`` free · ``S`` start (at most one) · ``G`` goal (one or
    more cells) · any other capital letter: a *named square*, a free cell that
    carries its name (a name may cover several cells).
Header keys
    ``name`` (the layout's name), ``start`` and ``goal`` (a named square, as in
    ``goal: F``, instead of drawing ``S`` / ``G``). Lines starting with ``;``
    are comments.

Coordinates: cell ``(row, col)`` counts rows from the north and columns from
the west; its centre is at world ``x = (col + 0.5)·s``,
``y = (rows − row − 0.5)·s`` for cell size ``s``. The world builder puts an
outer wall around the grid, so a layout need not draw a border.

Recommended import::

    from sim.layouts import load_layout
    lay = load_layout("old_town")        # shipped name, file path, layout text or "random:RxC:SEED"
    lay.doors()                           # {("A", "B"), ("B", "C"), ...}
"""

from __future__ import annotations

import re
from collections import deque
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

WALL, FREE, START, GOAL = "#", ".", "S", "G"

#: Maze actions: ``Discrete(5)``.
STAY, NORTH, EAST, SOUTH, WEST = range(5)
ACTION_NAMES = ("stay", "north", "east", "south", "west")
#: (d_row, d_col) of each action.
MOVES = ((0, 0), (-1, 0), (0, 1), (1, 0), (0, -1))
#: Heading (yaw, radians) of each move action; ``stay`` keeps the current one.
HEADINGS = (None, np.pi / 2, 0.0, -np.pi / 2, np.pi)

Cell = tuple[int, int]


def left_of(action: int) -> int:
    """The move 90° to the left of ``action`` (north → west); ``stay`` stays."""
    return action if action == STAY else (action - 2) % 4 + 1


def right_of(action: int) -> int:
    """The move 90° to the right of ``action`` (north → east); ``stay`` stays."""
    return action if action == STAY else action % 4 + 1


@dataclass(frozen=True)
class Layout:
    """A parsed maze. Build one with :func:`parse_layout` or :func:`load_layout`."""

    name: str
    grid: tuple[str, ...]
    start: Cell
    goals: frozenset[Cell]
    cell_size: float = 1.0
    _index: dict = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        # parse_layout guarantees this; a Layout built by hand must not make rows and cols fail later
        if not self.grid or not self.grid[0] or any(len(row) != len(self.grid[0]) for row in self.grid):
            raise ValueError(f"grid must be a non-empty tuple of rows of one non-zero length, got row lengths "
                             f"{[len(row) for row in self.grid]}")
        free = [(r, c) for r, row in enumerate(self.grid) for c, ch in enumerate(row) if ch != WALL]
        object.__setattr__(self, "_index", {cell: i for i, cell in enumerate(free)})

    @property
    def rows(self) -> int:
        return len(self.grid)

    @property
    def cols(self) -> int:
        return len(self.grid[0])

    @property
    def free_cells(self) -> list[Cell]:
        """Free cells in row-major order; their position in this list is the cell index."""
        return list(self._index)

    @property
    def n_free(self) -> int:
        return len(self._index)

    def cell_index(self, cell: Cell) -> int:
        """Index of a free cell in :attr:`free_cells` (``KeyError`` for a wall)."""
        return self._index[tuple(cell)]

    def is_free(self, cell: Cell) -> bool:
        r, c = cell
        return 0 <= r < self.rows and 0 <= c < self.cols and self.grid[r][c] != WALL

    def step(self, cell: Cell, action: int) -> Cell:
        """The cell reached by ``action`` from ``cell`` on the grid (a wall keeps it)."""
        dr, dc = MOVES[action]
        nxt = (cell[0] + dr, cell[1] + dc)
        return nxt if self.is_free(nxt) else tuple(cell)

    def neighbours(self, cell: Cell) -> dict[int, Cell]:
        """Open neighbours of ``cell``: ``{action: cell}`` for each move not blocked by a wall."""
        out = {}
        for a in (NORTH, EAST, SOUTH, WEST):
            nxt = self.step(cell, a)
            if nxt != tuple(cell):
                out[a] = nxt
        return out

    def cell_to_world(self, cell: Cell) -> tuple[float, float]:
        """Centre ``(x, y)`` of ``cell`` in metres."""
        r, c = cell
        s = self.cell_size
        return (c + 0.5) * s, (self.rows - r - 0.5) * s

    def world_to_cell(self, x: float, y: float) -> Cell:
        """The ``(row, col)`` containing world point ``(x, y)``."""
        s = self.cell_size
        return self.rows - 1 - int(y // s), int(x // s)

    def square_of(self, cell: Cell) -> str | None:
        """Name of the named square at ``cell``, or ``None``."""
        ch = self.grid[cell[0]][cell[1]]
        return ch if ch not in (WALL, FREE, START, GOAL) else None

    def squares(self) -> dict[str, list[Cell]]:
        """Named squares: ``{letter: [cells]}``, letters sorted."""
        out: dict[str, list[Cell]] = {}
        for cell in self._index:
            name = self.square_of(cell)
            if name:
                out.setdefault(name, []).append(cell)
        return dict(sorted(out.items()))

    def doors(self) -> set[tuple[str, str]]:
        """Pairs of named squares joined by a free path that crosses no other named square."""
        squares = self.squares()
        pairs: set[tuple[str, str]] = set()
        for name, cells in squares.items():
            seen = set(cells)
            queue = deque(cells)
            while queue:
                cell = queue.popleft()
                for nxt in self.neighbours(cell).values():
                    if nxt in seen:
                        continue
                    seen.add(nxt)
                    other = self.square_of(nxt)
                    if other is None:
                        queue.append(nxt)
                    elif other != name:
                        pairs.add(tuple(sorted((name, other))))
        return pairs

    def distances_to_goal(self) -> dict[Cell, int]:
        """Shortest number of moves from every free cell to the nearest goal (BFS)."""
        dist = {g: 0 for g in self.goals}
        queue = deque(self.goals)
        while queue:
            cell = queue.popleft()
            for nxt in self.neighbours(cell).values():
                if nxt not in dist:
                    dist[nxt] = dist[cell] + 1
                    queue.append(nxt)
        return dist

    def to_text(self) -> str:
        """The layout as text that :func:`parse_layout` reads back to an equal layout."""
        head = [f"name: {self.name}"]
        grid = [list(row) for row in self.grid]
        r, c = self.start
        if grid[r][c] in (FREE, START):  # drawn (parsed layouts keep their S), or a named square's header
            grid[r][c] = START
        else:
            head.append(f"start: {grid[r][c]}")
        for r, c in sorted(self.goals):
            if grid[r][c] == FREE:
                grid[r][c] = GOAL
        names = {self.square_of(g) for g in self.goals} - {None}
        head += [f"goal: {n}" for n in sorted(names)]
        return "\n".join(head + ["".join(row) for row in grid]) + "\n"


_HEADER = re.compile(r"^\s*([a-z_]+)\s*:\s*(.*?)\s*$")


def parse_layout(text: str, *, name: str | None = None, source: str = "<layout>", cell_size: float = 1.0) -> Layout:
    """Parse layout text (see the module docstring for the alphabet).

    Errors are ``ValueError``s naming ``source``, the line, and the grid row and column.
    """
    header: dict[str, tuple[str, int]] = {}
    rows: list[tuple[int, str]] = []  # (line number, row text)
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.rstrip()
        if not line or line.lstrip().startswith(";"):
            continue
        m = _HEADER.match(line)
        if m and not rows:
            key, value = m.groups()
            if key not in ("name", "start", "goal"):
                raise ValueError(f"{source}: line {lineno}: unknown header key {key!r} (allowed: name, start, goal)")
            header[key] = (value, lineno)
            continue
        rows.append((lineno, line))
    if not rows:
        raise ValueError(f"{source}: the layout has no grid rows")

    width = len(rows[0][1])
    starts: list[Cell] = []
    goals: list[Cell] = []
    for r, (lineno, row) in enumerate(rows):
        if len(row) != width:
            raise ValueError(
                f"{source}: line {lineno}, row {r}: ragged row of length {len(row)}, expected {width} like row 0"
            )
        for c, ch in enumerate(row):
            if ch == START:
                starts.append((r, c))
            elif ch == GOAL:
                goals.append((r, c))
            elif ch not in (WALL, FREE) and not ("A" <= ch <= "Z"):
                raise ValueError(
                    f"{source}: line {lineno}, row {r}, column {c}: unknown character {ch!r} "
                    f"(allowed: '#' wall, '.' free, 'S' start, 'G' goal, 'A'-'Z' named square)"
                )
    grid = tuple(row for _, row in rows)

    def square_cells(key: str) -> list[Cell]:
        value, lineno = header[key]
        if len(value) != 1 or not ("A" <= value <= "Z") or value in (START, GOAL):
            raise ValueError(f"{source}: line {lineno}: {key}: {value!r} must be the letter of a named square "
                             "('A'-'Z', not S or G: draw those in the grid instead)")
        cells = [(r, c) for r, row in enumerate(grid) for c, ch in enumerate(row) if ch == value]
        if not cells:
            raise ValueError(f"{source}: line {lineno}: {key}: {value!r} names no square of the grid")
        return cells

    if "start" in header:
        starts += square_cells("start")[:1]
    if "goal" in header:
        goals += square_cells("goal")
    if not starts:
        raise ValueError(f"{source}: no start: draw one 'S' cell or add a 'start: X' header")
    if len(starts) > 1:
        (r0, c0), (r1, c1) = starts[:2]
        raise ValueError(f"{source}: more than one start: row {r0}, column {c0} and row {r1}, column {c1}")
    if not goals:
        raise ValueError(f"{source}: no goal: draw a 'G' cell or add a 'goal: X' header")
    start = starts[0]
    if start in goals:
        raise ValueError(f"{source}: row {start[0]}, column {start[1]}: the start is a goal cell")

    title = name or header.get("name", ("layout",))[0]
    layout = Layout(name=title, grid=grid, start=start, goals=frozenset(goals), cell_size=cell_size)
    reachable = layout.distances_to_goal()
    if start not in reachable:
        gr, gc = min(goals)
        raise ValueError(
            f"{source}: unreachable goal: no path from the start at row {start[0]}, column {start[1]} "
            f"to the goal at row {gr}, column {gc}"
        )
    return layout


def generate_maze(rows: int, cols: int, seed: int) -> str:
    """A perfect maze (exactly one path between any two rooms) of ``rows × cols`` rooms.

    Randomised depth-first search from the north-west room with
    ``numpy.random.default_rng(seed)``; the grid is ``(2·rows+1) × (2·cols+1)``
    cells with the start in the north-west room and the goal in the south-east one.
    """
    if rows < 1 or rows * cols < 2:  # rows >= 1 and cols < 1: the product is below 2 already
        raise ValueError(f"random maze size must be at least 1x2 rooms (start and goal apart), got {rows}x{cols}")
    rng = np.random.default_rng(seed)
    grid = [[WALL] * (2 * cols + 1) for _ in range(2 * rows + 1)]
    visited = np.zeros((rows, cols), dtype=bool)
    stack = [(0, 0)]
    visited[0, 0] = True  # its cell grid[1][1] is drawn with the start at the end
    while stack:
        r, c = stack[-1]
        options = [(dr, dc) for dr, dc in MOVES[1:]
                   if 0 <= r + dr < rows and 0 <= c + dc < cols and not visited[r + dr, c + dc]]
        if not options:
            stack.pop()
            continue
        dr, dc = options[rng.integers(len(options))]
        grid[2 * r + 1 + dr][2 * c + 1 + dc] = FREE
        grid[2 * (r + dr) + 1][2 * (c + dc) + 1] = FREE
        visited[r + dr, c + dc] = True
        stack.append((r + dr, c + dc))
    grid[1][1] = START
    grid[2 * rows - 1][2 * cols - 1] = GOAL
    return f"name: random:{rows}x{cols}:{seed}\n" + "\n".join("".join(row) for row in grid) + "\n"


def models_dir() -> Path:
    """The shipped ``models/`` folder: installed as ``sim/models`` (no top-level ``models`` package to
    collide with a user's own), or the repository's ``models/`` when running from a checkout."""
    try:
        return Path(str(resources.files("sim.models")))
    except ModuleNotFoundError:
        return Path(__file__).resolve().parent.parent / "models"


def shipped_layouts() -> list[str]:
    """Names of the layouts shipped in ``models/mazes``."""
    return sorted(p.stem for p in (models_dir() / "mazes").glob("*.txt"))


_RANDOM = re.compile(r"^random:(\d+)x(\d+):(-?\d+)$")
#: A random maze of R x C rooms has (2R+1)(2C+1) cells; beyond this it is no longer a tabular world.
MAX_RANDOM_ROOMS = 250_000


def load_layout(spec: str | Layout, *, cell_size: float = 1.0) -> Layout:
    """A layout from a shipped name, a file path, ``random:RxC:SEED``, or the layout text itself."""
    if isinstance(spec, Layout):
        return spec
    if not isinstance(spec, str):
        raise ValueError(f"layout must be a string (name, path, text or 'random:RxC:SEED'), got {type(spec).__name__}")
    if "\n" in spec:
        return parse_layout(spec, source="<layout text>", cell_size=cell_size)
    m = _RANDOM.match(spec)
    if m:
        r, c, seed = map(int, m.groups())
        if seed < 0:
            raise ValueError(f"layout {spec!r}: the seed must be a non-negative integer, got {seed}")
        if r * c > MAX_RANDOM_ROOMS:
            raise ValueError(f"layout {spec!r}: {r}x{c} rooms; at most {MAX_RANDOM_ROOMS} rooms in all")
        return parse_layout(generate_maze(r, c, seed), source=spec, cell_size=cell_size)
    if spec.startswith("random:"):
        raise ValueError(f"layout {spec!r}: random layouts are written 'random:RxC:SEED', e.g. 'random:7x9:0'")
    shipped = models_dir() / "mazes" / f"{spec}.txt"
    if shipped.is_file():
        return parse_layout(shipped.read_text(), name=spec, source=f"models/mazes/{spec}.txt", cell_size=cell_size)
    path = Path(spec)
    if path.is_file():
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError as exc:
            raise ValueError(f"{path}: not a text layout file (byte {exc.start} is not UTF-8)") from None
        return parse_layout(text, name=path.stem, source=str(path), cell_size=cell_size)
    raise ValueError(
        f"layout {spec!r} is neither a shipped layout ({', '.join(shipped_layouts())}), "
        f"a file, layout text, nor 'random:RxC:SEED'"
    )
