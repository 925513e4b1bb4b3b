"""HMM benchmark: forward and Viterbi at T = 10,000, K = 50, M = 20 on one core.

Targets: ``forward`` ≤ 10 ms, ``forward_backward`` ≤ 25 ms, ``viterbi`` ≤ 30 ms. Prints the
best and median of the repeats. The three run numba-compiled; their numpy fallbacks (the
same to 1e-12, and bit for bit for Viterbi) are timed too. Textbook per-step loops (a normalised
forward; a Viterbi with ``max`` and ``argmax`` over ``delta[:, None] + log A``) are timed
beside ours as baselines measured in the same run: this machine is shared and noisy.

Run: ``python bench/hmm.py [--repeats 7]``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):  # one core
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import _isolate  # noqa: E402, F401

import numpy as np  # noqa: E402

from estimation import hmm  # noqa: E402
from estimation.hmm import forward, forward_backward, sample, viterbi  # noqa: E402


def plain_forward(pi, A, B, obs):
    alpha = np.empty((len(obs), len(pi)))
    a = pi * B[:, obs[0]]
    ll = 0.0
    for t in range(len(obs)):
        if t:
            a = (alpha[t - 1] @ A) * B[:, obs[t]]
        s = a.sum()
        ll += np.log(s)
        alpha[t] = a / s
    return alpha, ll


def plain_viterbi(pi, A, B, obs):
    logA, logB = np.log(A), np.log(B)
    T, K = len(obs), len(pi)
    back = np.zeros((T, K), dtype=np.intp)
    d = np.log(pi) + logB[:, obs[0]]
    for t in range(1, T):
        scores = d[:, None] + logA
        back[t] = scores.argmax(axis=0)
        d = scores.max(axis=0) + logB[:, obs[t]]
    path = [int(d.argmax())]
    for t in range(T - 1, 0, -1):
        path.append(int(back[t, path[-1]]))
    return np.array(path[::-1]), float(d.max())


def timed(fn, repeats):
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t0) * 1e3)
    return min(out), float(np.median(out))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=7)
    args = p.parse_args(argv)
    rng = np.random.default_rng(0)
    T, K, M = 10_000, 50, 20
    pi = rng.dirichlet(np.ones(K))
    A = rng.dirichlet(np.ones(K), size=K)
    B = rng.dirichlet(np.ones(M), size=K)
    _, obs = sample(pi, A, B, T, rng)
    a1, l1 = forward(pi, A, B, obs)
    a2, l2 = plain_forward(pi, A, B, obs)
    assert np.allclose(a1, a2) and abs(l1 - l2) < 1e-6 * abs(l1)
    assert np.array_equal(viterbi(pi, A, B, obs)[0], plain_viterbi(pi, A, B, obs)[0])
    logs = (np.log(pi), np.log(A), np.log(B.T[obs]))
    Bo = hmm._emissions(B, np.asarray(obs))
    for fn in (viterbi, forward, forward_backward):  # compile (or load numba's cache) before timing
        fn(pi, A, B, obs)

    def numpy_forward_backward():
        u, _ = hmm._forward_rows_numpy(pi, A, Bo)
        g = u / u.sum(axis=1, keepdims=True) * hmm._backward_rows_numpy(A, Bo)
        return g / g.sum(axis=1, keepdims=True)
    print(f"T={T:,}, K={K}, M={M}, one core; best / median of {args.repeats} (ms)")
    for name, fn, target in (("forward", lambda: forward(pi, A, B, obs), 10),
                             ("forward, numpy fallback (no numba)", lambda: hmm._forward_rows_numpy(pi, A, Bo), None),
                             ("plain per-step forward (baseline)", lambda: plain_forward(pi, A, B, obs), None),
                             ("forward_backward", lambda: forward_backward(pi, A, B, obs), 25),
                             ("forward_backward, numpy fallback", numpy_forward_backward, None),
                             ("viterbi", lambda: viterbi(pi, A, B, obs), 30),
                             ("viterbi, numpy fallback (no numba)", lambda: hmm._viterbi_numpy(*logs), None),
                             ("plain per-step viterbi (baseline)", lambda: plain_viterbi(pi, A, B, obs), None)):
        best, med = timed(fn, args.repeats)
        goal = f"   (target <= {target} ms)" if target else ""
        print(f"  {name:36s} {best:7.1f} / {med:7.1f}{goal}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
