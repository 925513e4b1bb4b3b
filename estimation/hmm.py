"""Hidden Markov models: forward, backward, forward-backward, Viterbi, Baum-Welch, sampling.

Conventions
-----------
``pi`` is ``(K,)``; ``A`` is ``(K, K)`` with ``A[i, j] = P(j | i)`` — or ``(T−1, K, K)`` for
a time-varying chain, ``A[t]`` taking step t to t+1 (a robot whose transition depends on
the commanded action); ``B`` is ``(K, M)`` with ``B[i, o] = P(o | i)``; ``obs`` is a
sequence of symbols in ``0..M−1``. Every input is validated (rows sum to one, shapes
agree, symbols in range) with a ``ValueError`` that names it.

::

    alpha, loglik = forward(pi, A, B, obs)        # alpha[t] = P(state_t | obs_0..t),  loglik = log P(obs)
    beta = backward(A, B, obs)                    # beta[t] ∝ P(obs_t+1..T−1 | state_t), rows rescaled
    gamma, loglik = forward_backward(pi, A, B, obs)   # gamma[t] = P(state_t | obs)
    path, logprob = viterbi(pi, A, B, obs)        # argmax_path P(path, obs), in log space
    fit = baum_welch(sequences, K, M, n_iter=100, tol=1e-6, seed=0)
    states, obs = sample(pi, A, B, T, rng)

The numpy recursions are vectorised over states, two calls a step, rescaling every few
steps (and every step when values would underflow); the posteriors and expected counts are formed afterwards in whole-array
operations. The forward, backward and Viterbi recursions are compiled with numba, which
at K = 50 beats numpy's two calls a step; the numpy implementations are the fallback
(the same to 1e-12 for forward and backward, bit for bit for Viterbi).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

_BLOCK = 8  # steps between rescalings in the recursions
_TINY = 1e-280


def _stochastic(name: str, P: np.ndarray, axis: int = -1) -> None:
    if not np.all(np.isfinite(P)) or np.any(P < 0):
        raise ValueError(f"{name} must hold finite probabilities >= 0")
    sums = P.sum(axis=axis)
    bad = np.flatnonzero(np.abs(sums - 1.0) > 1e-8)
    if bad.size:
        i = np.unravel_index(bad[0], sums.shape)
        raise ValueError(f"{name}: row {tuple(int(v) for v in i) if len(i) > 1 else int(i[0])} sums to "
                         f"{float(sums[i]):.6g}, not 1")


def check_hmm(pi, A, B, obs=None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """Validated float arrays (and the observations as ints); ``ValueError`` naming what is wrong."""
    pi = np.asarray(pi, dtype=np.float64)
    A = np.asarray(A, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    if pi.ndim != 1 or pi.size < 1:
        raise ValueError(f"pi must be a (K,) vector, got shape {pi.shape}")
    K = pi.size
    if A.shape[-2:] != (K, K) or A.ndim not in (2, 3):
        raise ValueError(f"A must be (K, K) = ({K}, {K}) or (T-1, K, K), got shape {A.shape}")
    if B.ndim != 2 or B.shape[0] != K or B.shape[1] < 1:
        raise ValueError(f"B must be (K, M) with K = {K} and M >= 1, got shape {B.shape}")
    _stochastic("pi", pi[None, :])
    _stochastic("A", A)
    _stochastic("B", B)
    if obs is None:
        return pi, A, B, None
    o = np.asarray(obs)
    if o.ndim != 1 or o.size < 1:
        raise ValueError(f"obs must be a non-empty 1-D sequence of symbols, got shape {o.shape}")
    if o.dtype.kind not in "iu":
        if o.dtype.kind == "f" and np.all(o == np.round(o)):
            o = o.astype(np.int64)
        else:
            raise ValueError(f"obs must hold integer symbols, got dtype {o.dtype}")
    bad = np.flatnonzero((o < 0) | (o >= B.shape[1]))
    if bad.size:
        raise ValueError(f"obs[{bad[0]}] = {o[bad[0]]} is not a symbol in 0..{B.shape[1] - 1}")
    if A.ndim == 3 and A.shape[0] != o.size - 1:
        raise ValueError(f"time-varying A must have T-1 = {o.size - 1} matrices, got {A.shape[0]}")
    return pi, A, B, o.astype(np.intp)


def _emissions(B: np.ndarray, obs: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(B.T)[obs]  # (T, K): P(obs_t | state), one row gather


def _impossible(t: int) -> ValueError:
    return ValueError(f"obs is impossible under the model (P(obs) = 0): obs[{t}] cannot follow obs[:{t}]"
                      if t else "obs is impossible under the model (P(obs) = 0): obs[0] has probability 0")


def _forward_rows_numpy(pi, A, Bo) -> tuple[np.ndarray, float]:
    """Unnormalised-per-row forward messages and log P(obs); ``ValueError`` if obs is impossible."""
    T, K = Bo.shape
    u = np.empty((T, K))
    np.multiply(pi, Bo[0], out=u[0])
    s = u[0].sum()
    if s <= 0.0:
        raise _impossible(0)
    u[0] /= s
    loglik = math.log(s)
    varying = A.ndim == 3
    dot, mul = np.dot, np.multiply
    t = 1
    while t < T:
        end = min(t + _BLOCK, T)
        for k in range(t, end):
            dot(u[k - 1], A[k - 1] if varying else A, out=u[k])
            mul(u[k], Bo[k], out=u[k])
        s = u[end - 1].sum()
        if s > _TINY:
            u[end - 1] /= s
            loglik += math.log(s)
        else:  # near underflow: redo the block normalising every step
            for k in range(t, end):
                dot(u[k - 1], A[k - 1] if varying else A, out=u[k])
                mul(u[k], Bo[k], out=u[k])
                s = u[k].sum()
                if s <= 0.0:  # this observation is impossible under the model
                    raise _impossible(k)
                u[k] /= s
                loglik += math.log(s)
        t = end
    return u, loglik


try:  # numba compiles the recursions: at K = 50 numpy's two calls a step dominate
    import numba
except ImportError:  # pragma: no cover - numba is a dependency; numpy is the fallback
    numba = None

if numba is not None:
    @numba.njit(cache=True, nogil=True)
    def _forward_kernel(pi, A, Bo, varying):  # pragma: no cover - compiled
        """Rows normalised every step; returns (u, loglik, the first impossible step or -1)."""
        T, K = Bo.shape
        u = np.empty((T, K))
        s = 0.0
        for j in range(K):
            u[0, j] = pi[j] * Bo[0, j]
            s += u[0, j]
        if s <= 0.0:
            return u, 0.0, 0
        for j in range(K):
            u[0, j] /= s
        loglik = np.log(s)
        acc = np.empty(K)
        for t in range(1, T):
            a = A[t - 1] if varying else A[0]
            acc[:] = 0.0
            for i in range(K):  # i outside, j inside: a multiply-add over a row, vectorised
                ui, row = u[t - 1, i], a[i]
                for j in range(K):
                    acc[j] += ui * row[j]
            s = 0.0
            for j in range(K):
                acc[j] *= Bo[t, j]
                s += acc[j]
            if s <= 0.0:
                return u, loglik, t
            for j in range(K):
                u[t, j] = acc[j] / s
            loglik += np.log(s)
        return u, loglik, -1

    @numba.njit(cache=True, nogil=True)
    def _backward_kernel(AT, Bo, varying):  # pragma: no cover - compiled
        """``AT[t][j, i]`` = A[t][i, j]. Rows scaled to a maximum of 1 every step; returns (beta,
        the failing step or -1)."""
        T, K = Bo.shape
        beta = np.empty((T, K))
        beta[T - 1] = 1.0
        acc = np.empty(K)
        for t in range(T - 2, -1, -1):
            at = AT[t] if varying else AT[0]
            acc[:] = 0.0
            for j in range(K):  # beta_t = A (Bo_t+1 * beta_t+1) as a sum of A's columns: vectorised
                w, col = Bo[t + 1, j] * beta[t + 1, j], at[j]
                for i in range(K):
                    acc[i] += col[i] * w
            m = 0.0
            for i in range(K):
                if acc[i] > m:
                    m = acc[i]
            if m <= 0.0:
                return beta, t
            for i in range(K):
                beta[t, i] = acc[i] / m
        return beta, -1


def _forward_rows_compiled(pi, A, Bo) -> tuple[np.ndarray, float]:
    u, loglik, bad = _forward_kernel(pi, np.ascontiguousarray(A if A.ndim == 3 else A[None]),
                                     np.ascontiguousarray(Bo), A.ndim == 3)
    if bad >= 0:
        raise _impossible(bad)
    return u, float(loglik)


def _backward_rows_compiled(A, Bo) -> np.ndarray:
    AT = np.ascontiguousarray(np.swapaxes(A if A.ndim == 3 else A[None], -1, -2))
    beta, bad = _backward_kernel(AT, np.ascontiguousarray(Bo), A.ndim == 3)
    if bad >= 0:
        raise ValueError(f"obs is impossible under the model (P(obs) = 0): obs[{bad + 1}:] cannot follow any state "
                         f"at step {bad}")
    return beta


def _forward_rows(pi, A, Bo) -> tuple[np.ndarray, float]:
    """The filtered distributions ``alpha`` (rows normalised) and log P(obs), by either implementation."""
    if numba is not None:
        return _forward_rows_compiled(pi, A, Bo)  # normalised every step already
    u, loglik = _forward_rows_numpy(pi, A, Bo)
    u /= u.sum(axis=1, keepdims=True)
    return u, loglik


def _backward_rows(A, Bo) -> np.ndarray:
    """Backward messages, each row scaled to a maximum of 1 (both implementations)."""
    if numba is not None:
        return _backward_rows_compiled(A, Bo)  # its rows already have a maximum of 1
    beta = _backward_rows_numpy(A, Bo)
    beta /= beta.max(axis=1, keepdims=True)
    return beta


def forward(pi, A, B, obs) -> tuple[np.ndarray, float]:
    """Scaled forward pass: ``alpha[t]`` = P(state_t | obs_0..t) and ``loglik`` = log P(obs).

    An observation sequence impossible under the model (P(obs) = 0) raises ``ValueError``
    naming the first step that cannot happen.
    """
    pi, A, B, obs = check_hmm(pi, A, B, obs)
    return _forward_rows(pi, A, _emissions(B, obs))


def _backward_rows_numpy(A, Bo) -> np.ndarray:
    T, K = Bo.shape
    beta = np.empty((T, K))
    beta[T - 1] = 1.0
    tmp = np.empty(K)
    varying = A.ndim == 3
    dot, mul = np.dot, np.multiply
    t = T - 2
    while t >= 0:
        end = max(t - _BLOCK, -1)
        for k in range(t, end, -1):
            mul(Bo[k + 1], beta[k + 1], out=tmp)
            dot(A[k] if varying else A, tmp, out=beta[k])
        m = beta[end + 1].max()
        if m > _TINY:
            beta[end + 1] /= m
        else:
            for k in range(t, end, -1):
                mul(Bo[k + 1], beta[k + 1], out=tmp)
                dot(A[k] if varying else A, tmp, out=beta[k])
                m = beta[k].max()
                if m <= 0:  # no state at k leads to what follows
                    raise ValueError(f"obs is impossible under the model (P(obs) = 0): obs[{k + 1}:] cannot "
                                     f"follow any state at step {k}")
                beta[k] /= m
        t = end
    return beta


def backward(A, B, obs) -> np.ndarray:
    """Backward messages: ``beta[t, i]`` ∝ P(obs_t+1..T−1 | state_t = i); each row rescaled
    (the scale cancels in every posterior). ``ValueError`` when what follows some step is
    impossible from every state."""
    B = np.asarray(B, dtype=np.float64)
    if B.ndim != 2 or B.shape[0] < 1:  # K comes from B here: the uniform pi below needs K >= 1
        raise ValueError(f"B must be a (K, M) matrix with K >= 1, got shape {B.shape}")
    K = B.shape[0]
    _, A, B, obs = check_hmm(np.full(K, 1.0 / K), A, B, obs)
    return _backward_rows(A, _emissions(B, obs))


def forward_backward(pi, A, B, obs, *, pairwise: bool = False):
    """Smoothed posteriors ``gamma[t]`` = P(state_t | obs) and ``loglik``.

    With ``pairwise=True`` also returns ``xi`` = Σ_t P(state_t = i, state_t+1 = j | obs), the
    expected transition counts that Baum-Welch needs, as ``(gamma, xi, loglik)``.
    """
    pi, A, B, obs = check_hmm(pi, A, B, obs)
    Bo = _emissions(B, obs)
    alpha, loglik = _forward_rows(pi, A, Bo)
    beta = _backward_rows(A, Bo)
    gamma = alpha * beta
    gamma /= gamma.sum(axis=1, keepdims=True)
    if not pairwise:
        return gamma, loglik
    W = Bo[1:] * beta[1:]  # (T-1, K)
    if A.ndim == 2:
        norm = np.einsum("tj,tj->t", alpha[:-1] @ A, W)
        xi = A * ((alpha[:-1] / norm[:, None]).T @ W)
    else:
        norm = np.einsum("ti,tij,tj->t", alpha[:-1], A, W)
        xi = np.einsum("ti,tij,tj->ij", alpha[:-1] / norm[:, None], A, W)
    return gamma, xi, loglik


def _viterbi_numpy(logpi, logA, logBo) -> tuple[np.ndarray, float]:
    """Vectorised over states: per step one (K, K) add, an argmax along rows and a gather."""
    T, K = logBo.shape
    varying = logA.ndim == 3
    logAT = np.ascontiguousarray(np.swapaxes(logA, -1, -2))  # [.., j, i]: the max over i runs along rows
    back = np.zeros((T, K), dtype=np.intp)
    d = logpi + logBo[0]
    tmp = np.empty((K, K))
    flat = tmp.reshape(-1)
    offsets = np.arange(K) * K
    for t in range(1, T):
        np.add(logAT[t - 1] if varying else logAT, d, out=tmp)
        b = tmp.argmax(axis=1)  # argmax and a gather are faster in numpy than max along rows
        back[t] = b
        d = flat[b + offsets]
        d += logBo[t]
    path = np.empty(T, dtype=np.intp)
    p = int(d.argmax())
    logprob = float(d[p])
    path[-1] = p
    for t in range(T - 1, 0, -1):
        p = back[t, p]
        path[t - 1] = p
    return path, logprob


if numba is not None:
    @numba.njit(cache=True, nogil=True)
    def _viterbi_kernel(logpi, logA, logBo, varying):  # pragma: no cover - compiled
        T, K = logBo.shape
        D = np.empty((T, K))  # D[t, j] = δ_t(j)
        D[0] = logpi + logBo[0]
        for t in range(1, T):
            a = logA[t - 1] if varying else logA[0]
            d, new = D[t - 1], D[t]
            new[:] = -np.inf
            for i in range(K):  # i outside, j inside: an elementwise max the compiler vectorises
                di, row = d[i], a[i]
                for j in range(K):
                    v = di + row[j]
                    if v > new[j]:
                        new[j] = v
            for j in range(K):
                new[j] += logBo[t, j]
        # Backtrack: the argmax over the very sums the forward pass maximised, the first maximum
        # winning as in numpy, so the path is the numpy implementation's bit for bit.
        path = np.empty(T, dtype=np.intp)
        p = 0
        for j in range(1, K):
            if D[T - 1, j] > D[T - 1, p]:
                p = j
        logprob = D[T - 1, p]
        path[T - 1] = p
        for t in range(T - 1, 0, -1):
            a = logA[t - 1] if varying else logA[0]
            best, arg = D[t - 1, 0] + a[0, p], 0
            for i in range(1, K):
                v = D[t - 1, i] + a[i, p]
                if v > best:
                    best, arg = v, i
            p = arg
            path[t - 1] = p
        return path, logprob


def _viterbi_compiled(logpi, logA, logBo) -> tuple[np.ndarray, float]:
    A3 = np.ascontiguousarray(logA if logA.ndim == 3 else logA[None])
    path, logprob = _viterbi_kernel(logpi, A3, logBo, logA.ndim == 3)
    return path, float(logprob)


def viterbi(pi, A, B, obs) -> tuple[np.ndarray, float]:
    """The most probable state path and its log joint probability log P(path, obs), in log space.

    δ_t(j) = max_i [δ_{t−1}(i) + log A(i, j)] + log B(j, o_t); the recursion runs compiled by numba
    when it imports, else vectorised in numpy; the two give the same path and score bit for bit.
    """
    pi, A, B, obs = check_hmm(pi, A, B, obs)
    with np.errstate(divide="ignore"):
        logA, logBo, logpi = np.log(A), np.log(_emissions(B, obs)), np.log(pi)
    return (_viterbi_compiled if numba is not None else _viterbi_numpy)(logpi, logA, logBo)


def sample(pi, A, B, T: int, seed: int | np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(states, obs)`` of length T drawn with ``seed`` (an int, or a Generator to draw from)."""
    rng = np.random.default_rng(seed)  # a Generator is used as it is
    pi, A, B, _ = check_hmm(pi, A, B)
    if T < 1:
        raise ValueError(f"T must be >= 1, got {T}")
    if A.ndim == 3 and A.shape[0] != T - 1:
        raise ValueError(f"time-varying A must have T-1 = {T - 1} matrices, got {A.shape[0]}")
    u = rng.random(T)
    cumA = np.cumsum(A, axis=-1)
    states = np.empty(T, dtype=np.intp)
    s = int(np.searchsorted(np.cumsum(pi), u[0], side="right"))
    states[0] = min(s, pi.size - 1)
    for t in range(1, T):
        row = cumA[t - 1, states[t - 1]] if A.ndim == 3 else cumA[states[t - 1]]
        states[t] = min(int(np.searchsorted(row, u[t], side="right")), pi.size - 1)
    cumB = np.cumsum(B, axis=1)[states]
    obs = np.minimum((rng.random(T)[:, None] >= cumB).sum(axis=1), B.shape[1] - 1)
    return states, obs


@dataclass
class HMMFit:
    """What :func:`baum_welch` returns."""

    pi: np.ndarray
    A: np.ndarray
    B: np.ndarray
    loglik: list[float] = field(default_factory=list)  # log P(all sequences) before each update
    converged: bool = False


def baum_welch(sequences: Sequence[Sequence[int]], n_states: int, n_symbols: int, *, n_iter: int = 100,
               tol: float = 1e-6, seed: int | np.random.Generator | None = None, init: tuple | None = None) -> HMMFit:
    """EM for (pi, A, B) over one or many sequences; the log-likelihood history never decreases.

    Starts from ``init = (pi, A, B)`` or, by default, Dirichlet draws from ``seed``. Stops
    when an iteration improves the log-likelihood by less than ``tol`` or after ``n_iter``.
    """
    if n_states < 1 or n_symbols < 1:
        raise ValueError(f"n_states and n_symbols must be >= 1, got {n_states} and {n_symbols}")
    if n_iter < 1:
        raise ValueError(f"n_iter must be >= 1, got {n_iter}")
    if isinstance(sequences, np.ndarray) and sequences.ndim == 1:
        sequences = [sequences]
    seqs = [np.asarray(s) for s in sequences]
    if not seqs:
        raise ValueError("sequences must hold at least one sequence")
    rng = np.random.default_rng(seed)
    if init is None:
        pi = rng.dirichlet(np.ones(n_states))
        A = rng.dirichlet(np.ones(n_states), size=n_states)
        B = rng.dirichlet(np.ones(n_symbols), size=n_states)
    else:
        pi, A, B, _ = check_hmm(*init)
        if A.shape != (n_states, n_states) or B.shape != (n_states, n_symbols):
            raise ValueError(f"init must be for {n_states} states and {n_symbols} symbols")
    for i, s in enumerate(seqs):
        try:
            check_hmm(pi, A, B, s)
        except ValueError as exc:
            raise ValueError(f"sequences[{i}]: {exc}") from None
    fit = HMMFit(pi, A, B)
    for _ in range(n_iter):
        pi_acc = np.zeros(n_states)
        A_acc = np.zeros((n_states, n_states))
        B_acc = np.zeros((n_states, n_symbols))
        total = 0.0
        for s in seqs:
            gamma, xi, ll = forward_backward(pi, A, B, s, pairwise=True)
            total += ll
            pi_acc += gamma[0]
            A_acc += xi
            np.add.at(B_acc.T, s, gamma)
        if fit.loglik and total - fit.loglik[-1] < tol:
            fit.loglik.append(total)
            fit.converged = True
            break
        fit.loglik.append(total)
        pi = pi_acc / pi_acc.sum()
        rows = A_acc.sum(axis=1, keepdims=True)
        A = np.where(rows > 0, A_acc / np.where(rows > 0, rows, 1.0), A)  # an unvisited state keeps its row
        rows = B_acc.sum(axis=1, keepdims=True)
        B = np.where(rows > 0, B_acc / np.where(rows > 0, rows, 1.0), B)
        fit.pi, fit.A, fit.B = pi, A, B
    return fit
