"""Small stand-ins the tests share: a Generator with given uniforms, an agent file rewritten."""

from __future__ import annotations

import json

import numpy as np


class Uniforms(np.random.Generator):
    """A Generator whose ``random()`` returns the given numbers, in order."""

    def __init__(self, *u):
        super().__init__(np.random.PCG64(0))
        self.u = list(u)

    def random(self, *args, **kwargs):
        return self.u.pop(0)


def resave(path, out, change=None, drop=(), **arrays):
    """The agent file ``path`` written again to ``out``: its JSON metadata passed through
    ``change(meta)``, the members in ``drop`` left out, ``arrays`` added or replaced."""
    with np.load(path) as f:
        data = {k: f[k] for k in f.files if k not in drop}
    meta = json.loads(str(data["meta"]))
    if change:
        change(meta)
    data["meta"] = np.array(json.dumps(meta))
    data.update(arrays)
    np.savez(out, **data)
    return out
