"""Cassandra's ``.POMDP`` file format, read and written: the format pomdp-solve, SARSOP and
POMDPs.jl read.

A file is a preamble, then entries; ``#`` starts a comment::

    discount: 0.95
    values: reward                     # or cost (rewards are then negated)
    states: tiger-left tiger-right     # or a count: states 2 (named 0, 1)
    actions: listen open-left open-right
    observations: tiger-left tiger-right
    start: 0.5 0.5                     # or: uniform, a state, start include: …, start exclude: …

    T: listen : tiger-left : tiger-left 1.0     # one probability
    T: open-left : tiger-left                   # a row over the end states
    0.5 0.5
    T: listen                                   # a matrix: S x S numbers, identity or uniform
    identity
    O: listen : tiger-left : tiger-left 0.85    # O: action : end-state : observation
    R: listen : * : * : * -1                    # R: action : start : end : observation

Any field may be ``*`` (all) or name its item by name or 0-based index; later entries
overwrite earlier ones. Errors name the file, the line and the token. Reading checks that
every row of T and O sums to 1 and names the row (and the line that set it last).

    from learning.pomdp_file import read_pomdp, write_pomdp
    model = read_pomdp("models/pomdp/tiger.pomdp")
    write_pomdp(model, "recordings/tiger-again.pomdp")
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .pomdp import POMDP, ROW_TOLERANCE

_TOKEN = re.compile(r"[^\s:]+|:")
_PREAMBLE = ("discount", "values", "states", "actions", "observations", "start")
_ENTRIES = {"T": ("actions", "states", "states"), "O": ("actions", "states", "observations"),
            "R": ("actions", "states", "states", "observations")}


class PomdpFileError(ValueError):
    """A .POMDP file that cannot be read: names the file, the line and the token."""


class _Statement:
    def __init__(self, keyword: str, line: int, tokens: list[tuple[str, int]]):
        self.keyword, self.line, self.tokens = keyword, line, tokens


def _statements(text: str, source: str) -> list[_Statement]:
    out: list[_Statement] = []
    for n, raw in enumerate(text.splitlines(), start=1):
        toks = _TOKEN.findall(raw.split("#", 1)[0])
        if not toks:
            continue
        head = toks[0]
        if len(toks) > 1 and toks[1] == ":" and (head in _PREAMBLE or head in _ENTRIES):
            out.append(_Statement(head, n, [(t, n) for t in toks[2:]]))
        elif head == "start" and len(toks) > 2 and toks[1] in ("include", "exclude") and toks[2] == ":":
            out.append(_Statement(f"start {toks[1]}", n, [(t, n) for t in toks[3:]]))
        elif out:
            out[-1].tokens += [(t, n) for t in toks]
        else:
            raise PomdpFileError(f"{source}:{n}: expected a preamble line such as 'discount: 0.95' (token "
                                 f"{head!r})")
    return out


class _Reader:
    def __init__(self, path: str):
        self.path = path

    def fail(self, line: int, message: str, token: str | None = None) -> PomdpFileError:
        tok = f" (token {token!r})" if token is not None else ""
        return PomdpFileError(f"{self.path}:{line}: {message}{tok}")

    def number(self, tok: str, line: int) -> float:
        try:
            v = float(tok)
        except ValueError:
            raise self.fail(line, "expected a number", tok) from None
        if not np.isfinite(v):
            raise self.fail(line, "expected a finite number", tok)
        return v

    def items(self, kind: str, tok: str, line: int) -> list[int]:
        """The indices a field names: ``*`` all, a name, or a 0-based index."""
        names = self.names[kind]
        if tok == "*":
            return list(range(len(names)))
        if tok in self.index[kind]:
            return [self.index[kind][tok]]
        if tok.isdecimal() and int(tok) < len(names):
            return [int(tok)]
        raise self.fail(line, f"not one of the {len(names)} {kind}", tok)

    def declare(self, st: _Statement) -> list[str]:
        toks = [t for t, _ in st.tokens]
        if len(toks) == 1 and toks[0].isdecimal():
            if int(toks[0]) < 1:
                raise self.fail(st.line, f"{st.keyword}: need at least one", toks[0])
            return [str(i) for i in range(int(toks[0]))]
        if not toks:
            raise self.fail(st.line, f"{st.keyword}: give a count or the names")
        if len(set(toks)) != len(toks):
            twice = next(t for i, t in enumerate(toks) if t in toks[:i])
            raise self.fail(st.line, f"{st.keyword}: a name given twice", twice)
        return toks

    def read(self, text: str) -> POMDP:
        statements = _statements(text, self.path)
        pre = {}
        for st in statements:
            if st.keyword in _PREAMBLE or st.keyword.startswith("start "):
                if st.keyword in pre:
                    raise self.fail(st.line, f"'{st.keyword}:' given twice (first on line {pre[st.keyword].line})")
                pre[st.keyword] = st
        for key in ("discount", "states", "actions", "observations"):
            if key not in pre:
                raise PomdpFileError(f"{self.path}: no '{key}:' line")
        self.names = {k: self.declare(pre[k]) for k in ("states", "actions", "observations")}
        self.index = {k: {n: i for i, n in enumerate(v)} for k, v in self.names.items()}
        S, A, Z = (len(self.names[k]) for k in ("states", "actions", "observations"))
        d = pre["discount"]
        if len(d.tokens) != 1:
            raise self.fail(d.line, "discount: expected one number")
        gamma = self.number(*d.tokens[0])
        if not 0.0 <= gamma <= 1.0:
            raise self.fail(d.line, "discount must be in [0, 1]", d.tokens[0][0])
        sign = 1.0
        if "values" in pre:
            v = [t for t, _ in pre["values"].tokens]
            if v not in (["reward"], ["cost"]):
                raise self.fail(pre["values"].line, "values: must be reward or cost", " ".join(v))
            sign = -1.0 if v == ["cost"] else 1.0
        start = self.start(pre, S)
        T, O, R4 = np.zeros((A, S, S)), np.zeros((A, S, Z)), np.zeros((A, S, S, Z))
        lines = {"T": np.zeros((A, S), dtype=int), "O": np.zeros((A, S), dtype=int)}
        for st in statements:
            if st.keyword in _ENTRIES:
                self.entry(st, {"T": T, "O": O, "R": R4}[st.keyword], lines.get(st.keyword))
        for kind, M in (("T", T), ("O", O)):
            sums = M.sum(axis=2)
            bad = np.argwhere(np.abs(sums - 1.0) > ROW_TOLERANCE)
            if len(bad):
                a, s = map(int, bad[0])
                end = "end state" if kind == "T" else "observation"
                where = f"line {lines[kind][a, s]}" if lines[kind][a, s] else "never set"
                raise PomdpFileError(
                    f"{self.path}:{lines[kind][a, s] or 0}: {kind}: {self.names['actions'][a]} : "
                    f"{self.names['states'][s]}: the probabilities over each {end} sum to {sums[a, s]:.10g}, "
                    f"not 1 (row {where})")
        R = sign * np.einsum("ast,atz,astz->as", T, O, R4)
        return POMDP(T, O, R, gamma, start, states=self.names["states"], actions=self.names["actions"],
                     observations=self.names["observations"], name=Path(self.path).stem)

    def start(self, pre: dict, S: int) -> np.ndarray:
        given = [k for k in ("start", "start include", "start exclude") if k in pre]
        if len(given) > 1:
            raise self.fail(pre[given[1]].line, f"'{given[1]}:' and '{given[0]}:' both given")
        if not given:
            return np.full(S, 1.0 / S)
        st = pre[given[0]]
        toks = st.tokens
        if given[0] == "start":
            if len(toks) == 1 and toks[0][0] == "uniform":
                return np.full(S, 1.0 / S)
            if len(toks) == 1 and not _is_number(toks[0][0]):
                b = np.zeros(S)
                b[self.items("states", *toks[0])] = 1.0
                return b
            if len(toks) != S:
                raise self.fail(st.line, f"start: expected {S} probabilities, got {len(toks)}")
            b = np.array([self.number(*t) for t in toks])
            if (b < 0).any():
                k = int(np.argmax(b < 0))
                raise self.fail(toks[k][1], "start: a probability must be >= 0", toks[k][0])
            if abs(b.sum() - 1.0) > ROW_TOLERANCE:
                raise self.fail(st.line, f"start: the probabilities sum to {b.sum():.10g}, not 1")
            return b
        chosen = np.zeros(S, dtype=bool)
        for t in toks:
            chosen[self.items("states", *t)] = True
        if given[0] == "start exclude":
            chosen = ~chosen
        if not chosen.any():
            raise self.fail(st.line, f"{given[0]}: leaves no state to start in")
        return chosen / chosen.sum()

    def entry(self, st: _Statement, M: np.ndarray, lines: np.ndarray | None) -> None:
        kinds = _ENTRIES[st.keyword]
        segments, cur = [], []
        for t, n in st.tokens:
            if t == ":":
                segments.append(cur)
                cur = []
            else:
                cur.append((t, n))
        segments.append(cur)
        if len(segments) > len(kinds):
            raise self.fail(st.line, f"{st.keyword}: expected at most {len(kinds)} fields separated by ':'")
        fields = []
        for i, seg in enumerate(segments):
            if not seg:
                raise self.fail(st.line, f"{st.keyword}: field {i + 1} is empty")
            if i < len(segments) - 1 and len(seg) != 1:
                raise self.fail(seg[1][1], f"{st.keyword}: one name per field", seg[1][0])
            fields.append(seg[0])
        values = segments[-1][1:]
        if st.keyword == "R" and len(fields) == 1:
            raise self.fail(st.line, "R: give at least the action and the start state (R: a : s …)")
        idx = [self.items(kind, *f) for kind, f in zip(kinds, fields)]
        rest = kinds[len(fields):]  # what the values run over
        shape = tuple(len(self.names[k]) for k in rest)
        vals = self.values(st, values, shape)
        for sel in np.ndindex(*(len(i) for i in idx)):
            key = tuple(idx[j][sel[j]] for j in range(len(idx)))
            M[key] = vals
            if lines is not None:
                lines[key[:2]] = st.line

    def values(self, st: _Statement, values: list[tuple[str, int]], shape: tuple) -> np.ndarray | float:
        line = values[0][1] if values else st.line
        words = [t for t, _ in values]
        if st.keyword == "T" and len(shape) == 2 and words == ["identity"]:
            return np.eye(shape[0])
        if st.keyword in ("T", "O") and shape and words == ["uniform"]:
            return np.full(shape, 1.0 / shape[-1])
        n = int(np.prod(shape)) if shape else 1
        if len(values) != n:
            what = "one number" if not shape else " x ".join(map(str, shape)) + " numbers"
            tok = values[n][0] if len(values) > n else None
            raise self.fail(values[n][1] if len(values) > n else line,
                            f"{st.keyword}: expected {what}, got {len(values)}", tok)
        arr = np.array([self.number(t, ln) for t, ln in values])
        if st.keyword in ("T", "O") and (arr < 0).any():
            k = int(np.argmax(arr < 0))
            raise self.fail(values[k][1], f"{st.keyword}: a probability must be >= 0", values[k][0])
        return arr.reshape(shape) if shape else float(arr[0])


def _is_number(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True


def parse_pomdp(text: str, source: str = "<text>") -> POMDP:
    """A :class:`~learning.pomdp.POMDP` from the text of a .POMDP file (see the module docstring)."""
    return _Reader(source).read(text)


def read_pomdp(path: str | Path) -> POMDP:
    """Read a .POMDP file; :class:`PomdpFileError` naming the file, line and token if it is bad."""
    path = Path(path)
    if path.is_dir():
        raise PomdpFileError(f"{path}: a folder, not a .POMDP file")
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise PomdpFileError(f"{path}: no such file") from None
    except UnicodeDecodeError:
        raise PomdpFileError(f"{path}: not a text file") from None
    return parse_pomdp(text, str(path))


def _name(n: str) -> str:
    clean = re.sub(r"[\s:#*]+", "_", str(n))
    return clean if clean and not clean[0].isdigit() else f"s{clean}"


def write_pomdp(model: POMDP, path: str | Path, *, comment: str | None = None) -> Path:
    """Write ``model`` as a .POMDP file that :func:`read_pomdp` (and pomdp-solve, SARSOP) read back
    to the same model: every number exact (``repr``), the expected rewards as ``R: a : s : * : *``."""
    path = Path(path)
    names, declared = {}, {}
    for k in ("states", "actions", "observations"):
        given = list(getattr(model, k))
        if given == [str(i) for i in range(len(given))]:  # numbered: declared by their count
            names[k], declared[k] = given, str(len(given))
            continue
        safe = [_name(x) for x in given]
        if len(set(safe)) != len(safe):  # names made safe collided: fall back to indices
            safe = [str(i) for i in range(len(safe))]
            declared[k] = str(len(safe))
        else:
            declared[k] = " ".join(safe)
        names[k] = safe
    out = []
    if comment:
        out += [f"# {line}" for line in comment.splitlines()]
    out += [f"discount: {model.gamma!r}", "values: reward", f"states: {declared['states']}",
            f"actions: {declared['actions']}", f"observations: {declared['observations']}",
            "start: " + " ".join(repr(float(p)) for p in model.start), ""]
    for a, an in enumerate(names["actions"]):
        out.append(f"T: {an}")
        out += [" ".join(repr(float(p)) for p in row) for row in model.T[a]]
        out.append(f"O: {an}")
        out += [" ".join(repr(float(p)) for p in row) for row in model.O[a]]
    for a, an in enumerate(names["actions"]):
        for s, sn in enumerate(names["states"]):
            out.append(f"R: {an} : {sn} : * : * {float(model.R[a, s])!r}")
    path.write_text("\n".join(out) + "\n", encoding="utf-8")
    return path
