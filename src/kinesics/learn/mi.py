"""Discrete information measures (plug-in estimates, in bits).

Every function takes label arrays of equal length ``T`` (any integer labels, or anything
:func:`numpy.unique` can sort) and returns bits. The estimates are the plug-in ones: the
empirical joint distribution is used as if it were the true one. They are biased upwards for
small samples (about ``(|X| - 1)(|Y| - 1) / (2 T ln 2)`` bits for independent variables), which
is why :class:`kinesics.learn.MIQuantizer` reports a chance baseline beside every value.
"""

from __future__ import annotations

import numpy as np

from kinesics.errors import KinesicsError


def _labels(x: np.ndarray, what: str) -> tuple[np.ndarray, int]:
    """Dense labels ``0..n-1`` of a 1-D array, and ``n``."""
    x = np.asarray(x)
    if x.ndim != 1:
        raise KinesicsError(f"{what} must be a 1-D array of labels, got shape {x.shape}")
    if x.size == 0:
        raise KinesicsError(f"{what} is empty: information measures need at least one sample")
    if x.dtype.kind in "iub" and x.min() >= 0 and x.max() < 4 * x.size + 1024:
        dense = x.astype(np.int64, copy=False)
        return dense, int(dense.max()) + 1
    _, dense = np.unique(x, return_inverse=True)
    dense = dense.reshape(-1)
    return dense, int(dense.max()) + 1


def _check_pair(x: np.ndarray, y: np.ndarray) -> None:
    if np.shape(x) != np.shape(y):
        raise KinesicsError(
            f"label arrays must have the same length, got shapes {np.shape(x)} and {np.shape(y)}"
        )


def xlogx_bits(n: np.ndarray) -> np.ndarray:
    """``n * log2(n)`` elementwise with ``0 log 0 = 0``, as floats."""
    n = np.asarray(n, dtype=float)
    out = np.zeros_like(n)
    pos = n > 0
    out[pos] = n[pos] * np.log2(n[pos])
    return out


def entropy_from_counts(counts: np.ndarray) -> float:
    """Entropy in bits of the distribution given by nonnegative ``counts`` (any shape)."""
    counts = np.asarray(counts, dtype=float).reshape(-1)
    n = counts.sum()
    if n <= 0:
        return 0.0
    return float(np.log2(n) - xlogx_bits(counts).sum() / n)


def entropy(x: np.ndarray) -> float:
    """Entropy ``H(x)`` in bits of a label array ``x`` of shape ``(T,)``."""
    dense, n = _labels(x, "x")
    return entropy_from_counts(np.bincount(dense, minlength=n))


def contingency(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Joint count table ``(|X|, |Y|)`` of two label arrays of shape ``(T,)``."""
    _check_pair(x, y)
    dx, nx = _labels(x, "x")
    dy, ny = _labels(y, "y")
    return np.bincount(dx * ny + dy, minlength=nx * ny).reshape(nx, ny)


def mutual_information_from_counts(table: np.ndarray) -> float:
    """Mutual information in bits of a joint count table ``(|X|, |Y|)``."""
    table = np.asarray(table, dtype=float)
    if table.ndim != 2:
        raise KinesicsError(f"a contingency table must be 2-D, got shape {table.shape}")
    T = table.sum()
    if T <= 0:
        return 0.0
    mi = (xlogx_bits(table).sum() - xlogx_bits(table.sum(axis=1)).sum()
          - xlogx_bits(table.sum(axis=0)).sum() + T * np.log2(T)) / T
    return float(max(mi, 0.0))  # rounding can give -1e-17


def mutual_information(x: np.ndarray, y: np.ndarray) -> float:
    """Mutual information ``I(x; y)`` in bits between two label arrays of shape ``(T,)``.

    Plug-in estimate ``sum p(x, y) log2(p(x, y) / (p(x) p(y)))``; 0 when either is constant.
    """
    return mutual_information_from_counts(contingency(x, y))


def conditional_entropy(x: np.ndarray, given: np.ndarray) -> float:
    """Conditional entropy ``H(x | given)`` in bits of label arrays of shape ``(T,)``.

    Equals ``H(x) - I(x; given)``; minimising it over a discretisation of ``given`` is the
    same as maximising the mutual information (the paper's "maximise H[m|a]").
    """
    table = contingency(given, x)  # rows: values of ``given``
    # H(x | g) = H(g, x) - H(g)
    h = entropy_from_counts(table) - entropy_from_counts(table.sum(axis=1))
    return float(max(h, 0.0))


def joint_labels(levels: np.ndarray, n_levels: np.ndarray | None = None) -> np.ndarray:
    """One label per row of an integer array ``(T, S)``: the mixed-radix index of the row.

    Parameters
    ----------
    levels : ndarray of int, shape (T, S)
        Nonnegative levels per column.
    n_levels : ndarray of int, shape (S,), optional
        Number of levels of each column (default: ``max + 1`` per column). The last column
        varies fastest, as in :func:`itertools.product`.

    Returns
    -------
    ndarray of int64, shape (T,)
    """
    levels = np.asarray(levels)
    if levels.ndim != 2:
        raise KinesicsError(f"levels must have shape (T, S), got {levels.shape}")
    if levels.shape[1] == 0:
        return np.zeros(levels.shape[0], dtype=np.int64)
    if n_levels is None:
        n_levels = levels.max(axis=0) + 1
    n_levels = np.asarray(n_levels, dtype=np.int64)
    strides = np.ones(len(n_levels), dtype=np.int64)
    if len(n_levels) > 1:
        strides[:-1] = np.cumprod(n_levels[::-1])[::-1][1:]
    return levels.astype(np.int64) @ strides

