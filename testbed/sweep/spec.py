"""The spec: a sweep's TOML file, read and checked.

A spec names the experiment, ``[base]``, ``[grid]``, ``[random]`` and the seeds (its format:
:mod:`testbed.sweep`). :func:`load_spec` refuses, naming the key, whatever would go wrong
once cells run: an unknown key or parameter, ``seed`` (the sweep sets each cell's), an empty
list or a value listed twice, a draw with no range, and random draws that repeat a setting.
:func:`_draws` gives a spec's random draws: the same for the same master seed, whatever else
the spec holds.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import ConfigError, _fields, load_toml

SPEC_KEYS = ("experiment", "seeds", "seed", "base", "grid", "random", "probe_every")


@dataclass
class Spec:
    experiment: str
    base: dict
    grid: dict  # dotted name -> list of values
    random: dict  # dotted name -> {low, high, log, int} or a list of choices
    count: int  # random draws per grid point (0: none)
    replicates: list  # the seed list: replicate ids
    seed: int  # master seed
    probe_every: int  # learn: episodes between greedy probes
    source: str

    def canonical(self) -> dict:
        return {"experiment": self.experiment, "base": self.base, "grid": self.grid, "random": self.random,
                "count": self.count, "seeds": self.replicates, "seed": self.seed, "probe_every": self.probe_every}


def _flatten(table: dict, prefix: str = "") -> dict:
    """``{"env_kwargs": {"layout": [...]}}`` → ``{"env_kwargs.layout": [...]}``."""
    out = {}
    for k, v in table.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict) and not ({"low", "high"} & set(v)):
            out.update(_flatten(v, name + "."))
        else:
            out[name] = v
    return out


def _cls(experiment: str):
    from ..experiments import EXPERIMENTS
    return EXPERIMENTS[experiment][0]


def _check_name(cls, name: str, where: str) -> None:
    fields = {f.name: f for f in _fields(cls)}
    head, _, rest = name.partition(".")
    f = fields.get(head)
    if f is None:
        raise ConfigError(f"{where}: unknown parameter {name!r} for {cls.__name__} (known: "
                          f"{', '.join(sorted(fields))})")
    if head == "seed":
        raise ConfigError(f"{where}: {name!r} is set by the sweep for each cell (from the master seed and the "
                          "cell's key); set the sweep's top-level seed instead")
    if rest and f.metadata["kind"] is not dict:
        raise ConfigError(f"{where}: {name!r}: {head} is not a table, so it has no key {rest!r}")


def load_spec(path: Path) -> Spec:
    """The spec at ``path``, checked: unknown keys and parameters, empty lists, bad draws."""
    data = load_toml(Path(path))
    src = str(path)
    for k in data:
        if k not in SPEC_KEYS:
            raise ConfigError(f"{src}: unknown key {k!r} (known: {', '.join(SPEC_KEYS)})")
    from ..experiments import EXPERIMENTS
    experiment = data.get("experiment")
    if experiment not in EXPERIMENTS:
        raise ConfigError(f"{src}: experiment = {experiment!r}: must be one of {', '.join(EXPERIMENTS)}")
    cls = _cls(experiment)
    seeds = data.get("seeds", 1)
    if isinstance(seeds, bool) or not (isinstance(seeds, int) and seeds >= 1 or isinstance(seeds, list)
                                       and seeds and all(isinstance(s, int) and not isinstance(s, bool)
                                                         and s >= 0 for s in seeds)):
        raise ConfigError(f"{src}: seeds = {seeds!r}: must be a count >= 1 or a non-empty list of integers >= 0")
    replicates = list(range(seeds)) if isinstance(seeds, int) else list(seeds)
    if len(set(replicates)) != len(replicates):
        raise ConfigError(f"{src}: seeds = {seeds!r}: a seed is listed twice")
    master = data.get("seed", 0)
    if isinstance(master, bool) or not isinstance(master, int) or master < 0:
        raise ConfigError(f"{src}: seed = {master!r}: must be an integer >= 0")
    probe = data.get("probe_every", 10)
    if isinstance(probe, bool) or not isinstance(probe, int) or probe < 1:
        raise ConfigError(f"{src}: probe_every = {probe!r}: must be an integer >= 1")
    for table in ("base", "grid", "random"):
        if not isinstance(data.get(table, {}), dict):
            raise ConfigError(f"{src}: [{table}] must be a table of {cls.__name__} options")
    base = data.get("base", {})
    for name in base:
        _check_name(cls, name, f"{src}: [base]")
    grid = _flatten(data.get("grid", {}))
    for name, values in grid.items():
        _check_name(cls, name, f"{src}: [grid]")
        if not isinstance(values, list):
            raise ConfigError(f"{src}: [grid] {name} = {values!r}: must be a list of values")
        if not values:
            raise ConfigError(f"{src}: [grid] {name} = []: must name at least one value")
        dup = _repeated(values)
        if dup is not None:
            raise ConfigError(f"{src}: [grid] {name} lists {json.dumps(dup)} twice: each value must be a different "
                              "setting (replicates come from seeds)")
    rnd = dict(data.get("random", {}))
    count = rnd.pop("count", 0)
    least = 1 if rnd else 0  # a count with nothing to draw may be 0
    if isinstance(count, bool) or not isinstance(count, int) or count < least:
        raise ConfigError(f"{src}: [random] count = {count!r}: must be an integer >= {least}")
    rnd = _flatten(rnd)
    for name, d in rnd.items():
        _check_name(cls, name, f"{src}: [random]")
        if name in grid:
            raise ConfigError(f"{src}: {name!r} is both in [grid] and in [random]")
        if isinstance(d, list):
            if not d:
                raise ConfigError(f"{src}: [random] {name} = []: must name at least one choice")
            dup = _repeated(d)
            if dup is not None:
                raise ConfigError(f"{src}: [random] {name} lists the choice {json.dumps(dup)} twice")
            continue
        if not isinstance(d, dict) or set(d) - {"low", "high", "log", "int"} or not {"low", "high"} <= set(d):
            raise ConfigError(f"{src}: [random] {name} = {d!r}: must be a list of choices or "
                              "{ low = …, high = … } (optional log = true, int = true)")
        lo, hi = d["low"], d["high"]
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in (lo, hi)) \
                or not lo < hi or (d.get("log") and lo <= 0):
            raise ConfigError(f"{src}: [random] {name}: needs finite low < high (and low > 0 with log), got "
                              f"low = {lo!r}, high = {hi!r}")
    spec = Spec(experiment, base, grid, rnd, int(count), replicates, int(master), int(probe), src)
    draws = [json.dumps(d, sort_keys=True) for d in _draws(spec)]
    if len(set(draws)) < len(draws):
        first = next(d for i, d in enumerate(draws) if d in draws[:i])
        raise ConfigError(f"{src}: [random] draws the same setting {first} twice in {count} draws (too few "
                          "choices or integers for the count): lower count, or widen the ranges")
    return spec


def _repeated(values: list):
    """The first value listed twice (compared as canonical JSON: 1 and 1.0 are one setting), or None."""
    seen = set()
    for v in values:
        key = json.dumps(v, sort_keys=True)
        if key in seen or (isinstance(v, float) and v.is_integer() and json.dumps(int(v)) in seen) \
                or (isinstance(v, int) and not isinstance(v, bool) and json.dumps(float(v)) in seen):
            return v
        seen.add(key)
    return None


def _draws(spec: Spec) -> list[dict]:
    if not spec.random:
        return [{}]
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([spec.seed, 0x5EED])))
    out = []
    for _ in range(spec.count):
        d = {}
        for name, r in sorted(spec.random.items()):
            if isinstance(r, list):
                d[name] = r[int(rng.integers(len(r)))]
            elif r.get("int"):
                d[name] = int(rng.integers(int(r["low"]), int(r["high"]) + 1))
            elif r.get("log"):
                d[name] = float(math.exp(rng.uniform(math.log(r["low"]), math.log(r["high"]))))
            else:
                d[name] = float(rng.uniform(r["low"], r["high"]))
        out.append(d)
    return out
