"""The cells: a spec's grid points × draws × seeds, each with its seed and its config.

A cell's key is the canonical JSON of its parameters and replicate, its id a short hash of
the key (its row's file name). Its seed comes from the master seed and the replicate alone
(:func:`cell_seed`): every grid point runs on the same seeds, and a cell's seed does not
change as the grid grows. :func:`check_cells` builds every distinct config before any runs.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass

import numpy as np

from ..config import ConfigError, from_dict
from .spec import Spec, _cls, _draws


@dataclass
class Cell:
    params: dict  # dotted name -> value
    replicate: int
    key: str  # canonical JSON of params and replicate
    id: str  # a short hash of the key: the row's file name
    seed: int  # from the master seed and the replicate: the same at every grid point


def cell_seed(master: int, key: str) -> int:
    """A seed from ``SeedSequence(master, spawn_key=…)`` of ``key``'s SHA-256 words (a cell's key is
    its replicate's, so grid points share their seeds)."""
    words = np.frombuffer(hashlib.sha256(key.encode()).digest()[:16], dtype=np.uint32).tolist()
    return int(np.random.SeedSequence(master, spawn_key=tuple(words)).generate_state(1)[0])


def cells(spec: Spec) -> list[Cell]:
    names = sorted(spec.grid)
    points = [dict(zip(names, combo)) for combo in itertools.product(*(spec.grid[n] for n in names))]
    out = []
    for point in points:
        for draw in _draws(spec):
            params = {**point, **draw}
            for r in spec.replicates:
                key = json.dumps({"params": params, "replicate": r}, sort_keys=True)
                out.append(Cell(params, r, key, hashlib.sha256(key.encode()).hexdigest()[:16],
                                cell_seed(spec.seed, json.dumps({"replicate": r}))))
    return out


def cell_config(spec: Spec, cell: Cell) -> dict:
    """The experiment's config, as a dict, for one cell: base, then the cell's parameters, then its seed."""
    data = json.loads(json.dumps(spec.base))
    for name, value in json.loads(json.dumps(cell.params)).items():  # copies: a table is not the spec's own
        head, _, rest = name.partition(".")
        if rest:
            data.setdefault(head, {})[rest] = value
        else:
            data[head] = value
    data["seed"] = cell.seed
    return data


def check_cells(spec: Spec, todo: list[Cell]) -> None:
    """Every cell's config built and checked before anything runs; the first bad one is named."""
    cls = _cls(spec.experiment)
    seen, worlds = set(), set()
    for cell in todo:
        key = json.dumps(cell.params, sort_keys=True)
        if key in seen:
            continue
        seen.add(key)
        where = f"{spec.source}: cell {cell.params}"
        cfg = from_dict(cls, cell_config(spec, cell), where)
        if spec.experiment == "learn":  # the world itself, made once per distinct one (a layout that is not there)
            from .. import learn
            world = json.dumps([cfg.env, cfg.env_kwargs, cfg.discretizer, cfg.algorithm], sort_keys=True)
            if world not in worlds:
                worlds.add(world)
                try:
                    learn.check_world(cfg)
                except ConfigError as exc:
                    raise ConfigError(f"{where}: {exc}") from None
