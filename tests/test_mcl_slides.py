"""MCL's motion model of a blocked move: the robot rolls along the wall it turns against, and
friction holds part of its offset along it (estimation.maze.mcl.MotionModel.slide_keep and
slide_roll, measured by measure_slides). Every expected pose below is worked by hand from the
model's tables; cell (5, 5) of the labyrinth, centre (5.5, 5.5), has walls north and west."""

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest

import sim  # noqa: F401  (registers the testbed's envs)
from estimation.maze.mcl import MotionModel, measure_slides, sample_motion
from estimation.maze.range_models import WallMap

EXACT = MotionModel.exact()
NORTH, EAST, SOUTH, WEST = 1, 2, 3, 4
X, Y = 5.5, 5.5


@pytest.fixture
def walls():
    return WallMap("labyrinth")


def _move(walls, pose, action, model=EXACT, slip=0.0, n=1, seed=0):
    return sample_motion(np.tile(np.asarray(pose, dtype=np.float64), (n, 1)), action, np.random.default_rng(seed),
                         walls=walls, slip=slip, model=model)


def test_the_cell_has_walls_north_and_west_only(walls):
    assert [bool(walls.free(np.array([X + dx]), np.array([Y + dy]))[0])
            for dx, dy in ((0, 1), (1, 0), (0, -1), (-1, 0))] == [False, True, True, False]


def test_a_left_quarter_turn_into_the_west_wall_rolls_north(walls):
    # facing north, the move west turns +pi/2: blocked from the centre, the table's share 0.596
    out = _move(walls, [X, Y, math.pi / 2], WEST)[0]
    made = 0.596 * math.pi / 2
    assert out[0] == pytest.approx(X - 0.2)  # up against the wall: half a cell less the radius 0.3
    assert out[1] == pytest.approx(Y + 0.129 * made)  # 0.1208 m to the robot's right
    assert out[2] == pytest.approx(math.pi / 2 + made)


def test_a_veer_into_a_wall_with_a_half_turn_rolls_a_quarter_of_a_metre(walls):
    # commanded south from the centre facing east; slip 1 veers every move: left to east (free, no
    # turn) or right to west (blocked, a half turn, share 0.585 of -pi). Maze-v0 ends that move
    # 0.235 m south of the centre line.
    out = _move(walls, [X, Y, 0.0], SOUTH, slip=1.0, n=400, seed=3)
    west = out[out[:, 0] < X]
    east = out[out[:, 0] > X]
    assert len(west) and len(east) and len(west) + len(east) == 400
    assert np.allclose(east, [X + 1.0, Y, 0.0])
    made = 0.585 * -math.pi
    assert np.allclose(west, [X - 0.2, Y + 0.129 * made, made])  # y = 5.5 - 0.2371


def test_friction_holds_the_offset_along_the_wall_off_the_centre(walls):
    # pressed against the north wall 0.15 m east of the centre line: the offset along the wall (on
    # the axis 90 degrees left of north, i.e. west) is -0.15
    pose = [X + 0.15, Y + 0.2, math.pi / 2]
    straight = _move(walls, pose, NORTH)[0]  # no turn: 0.777 of the offset kept
    assert straight[:2] == pytest.approx([X + 0.777 * 0.15, Y + 0.2])
    turned = _move(walls, [X + 0.15, Y + 0.2, 0.0], NORTH)[0]  # facing east: +pi/2, off-centre share 0.279
    made = 0.279 * math.pi / 2
    assert turned[:2] == pytest.approx([X + 0.777 * 0.15 + 0.044 * made, Y + 0.2])
    assert turned[2] == pytest.approx(made)


def test_a_free_move_reaches_the_next_centre_whatever_the_offset(walls):
    out = _move(walls, [X + 0.15, Y + 0.2, 0.3], EAST)[0]
    assert out[:2] == pytest.approx([X + 1.0, Y])


def test_without_the_slide_the_robot_ends_on_the_centre_line(walls):
    flat = dataclasses.replace(EXACT, slide_keep=(0.0, 0.0), slide_roll=(0.0, 0.0))
    assert _move(walls, [X, Y, math.pi / 2], WEST, model=flat)[0][:2] == pytest.approx([X - 0.2, Y])
    assert _move(walls, [X + 0.15, Y + 0.2, 0.0], NORTH, model=flat)[0][:2] == pytest.approx([X, Y + 0.2])
    # each situation takes its own entry: swapping them moves the off-centre robot by the other's
    swapped = dataclasses.replace(EXACT, slide_keep=(0.777, 0.471))
    assert _move(walls, [X + 0.15, Y + 0.2, math.pi / 2], NORTH, model=swapped)[0][0] == pytest.approx(X + 0.471 * 0.15)


class _Wall:
    """A stand-in Maze-v0 of 2 m cells whose every move is blocked: the robot ends 0.7 m from the
    centre towards the move, and along the wall at ``keep[o] · a + roll[o] · θ`` (o = 0 when it
    started within 0.1 m of the centre), turning 0.8 of each commanded turn; each reset puts it
    a little off the centre, and every third move ends the episode."""

    keep, roll = (0.5, 0.75), (-0.1, -0.05)

    def __init__(self):
        self.x = self.y = 1.0
        self.yaw, self.t, self.resets = 0.0, 0, 0

        class unwrapped:  # noqa: N801
            class layout:  # noqa: N801
                cell_size = 2.0
        self.unwrapped = unwrapped

    def _obs(self):
        return np.array([self.x, self.y, 0.0, 0.0, self.yaw])

    def reset(self, seed=None):
        self.resets += 1
        self.x, self.y, self.yaw = 1.0 + 0.02 * (self.resets % 4), 1.0 - 0.03 * (self.resets % 3), 0.0
        return self._obs(), {"cell": (0, 0)}

    def step(self, a):
        self.t += 1
        h = {1: math.pi / 2, 2: 0.0, 3: -math.pi / 2, 4: math.pi}[a]
        made = 0.8 * ((h - self.yaw + math.pi) % (2 * math.pi) - math.pi)
        ax, ay = -round(math.sin(h)), round(math.cos(h))
        along = (self.x - 1.0) * ax + (self.y - 1.0) * ay
        o = int(math.hypot(self.x - 1.0, self.y - 1.0) > 0.1)
        along = self.keep[o] * along + self.roll[o] * made
        self.x = 1.0 + 0.7 * round(math.cos(h)) + along * ax
        self.y = 1.0 + 0.7 * round(math.sin(h)) + along * ay
        self.yaw = (self.yaw + made + math.pi) % (2 * math.pi) - math.pi
        return self._obs(), 0.0, self.t % 3 == 0, False, {"cell": (0, 0), "move": a}


def test_measure_slides_fits_keep_and_roll_by_situation():
    keep, roll, sd, count = measure_slides(_Wall(), moves=300, seed=0)
    assert count.tolist() == [100, 100]  # each episode: a move from near the centre, one off it, one ending it
    assert keep == pytest.approx(_Wall.keep) and roll == pytest.approx(_Wall.roll)
    assert sd == pytest.approx([0.0, 0.0], abs=1e-12)


class _Free(_Wall):
    def step(self, a):
        obs, r, te, tr, info = super().step(a)
        return obs, r, te, tr, {**info, "cell": (0, self.t)}  # every move reaches another cell


def test_measure_slides_gives_nan_for_situations_never_seen():
    keep, roll, sd, count = measure_slides(_Free(), moves=30, seed=0)
    assert count.tolist() == [0, 0]
    assert np.isnan(keep).all() and np.isnan(roll).all() and np.isnan(sd).all()


def test_the_defaults_are_the_measured_slides_of_the_labyrinth():
    env = gym.make("testbed/Maze-v0", layout="labyrinth", slip=0.2)
    keep, roll, sd, count = measure_slides(env, moves=1500, seed=2)
    assert count.min() > 200
    m = MotionModel()
    assert np.abs(keep - m.slide_keep).max() < 0.05 and np.abs(roll - m.slide_roll).max() < 0.01
    assert sd[0] < 0.005 and sd[1] < 0.04  # from the centre the slide is all but exact


def test_the_model_lands_where_maze_v0_does_after_a_half_turn_into_a_wall():
    # one real step: (5, 5) facing east, commanded west (blocked, a half turn from the centre, which
    # the wrap makes -pi, clockwise): Maze-v0 ends at y = 5.2647, rolled 0.235 m south along the
    # west wall; the exact model at 5.2629 (0.129 * 0.585 * pi = 0.237 m), yaw -1.836 and -1.838
    env = gym.make("testbed/Maze-v0", layout="labyrinth", slip=0.0)
    obs, _ = env.reset(seed=0, options={"start": (5, 5)})
    assert obs[[0, 1, 4]].tolist() == pytest.approx([X, Y, 0.0])
    obs, *_ = env.step(WEST)
    model = sample_motion(np.array([[X, Y, 0.0]]), WEST, np.random.default_rng(0), walls=WallMap("labyrinth"),
                          slip=0.0, model=EXACT)[0]
    assert np.abs(obs[[0, 1]] - model[:2]).max() < 0.01 and abs(obs[4] - model[2]) < 0.02
    assert Y - model[1] > 0.2 and Y - obs[1] > 0.2  # rolled along the wall, not left on the centre line
