"""Information-optimal quantization of the voice features (DESIGN.md, step 4).

Each audio dimension is cut by the threshold(s) that maximise the mutual information with the
motion codes, ``I(m; a)``; the paper's rule then picks one dimension or the best pitch plus the
best intensity dimension. A chance baseline (the same search after circularly shifting the
audio against the motion) says whether a value means anything.

Threshold search
----------------
For one dimension the data values are sorted once (``O(T log T)``). A cut between two
consecutive *distinct* values ``v_lo < v_hi`` puts every frame with value ``< t`` low and
every other frame high, with ``t`` strictly between them (their midpoint), so equal values are
never split. With ``n_ak`` frames of code ``k`` on side ``a``,
``T I = sum n_ak log n_ak - sum n_a log n_a - sum n_k log n_k + T log T``; for every cut at
once, ``sum_k n_lowk log n_lowk`` is a cumulative sum over the sorted frames of the increments
``(r + 1) log(r + 1) - r log r`` (``r``: how many frames of the same code came before), and the
high side likewise from the other end, with ``n log2 n`` looked up in a table. Every cut
between distinct values is scored (an exhaustive search) in ``O(T)`` after the sort, plus one
``O(T)`` radix sort of the codes. More than two levels are found greedily: each extra cut is
the one that raises the MI most given the cuts already chosen (all candidates scored at once,
each inside its current segment).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
from itertools import product

import numpy as np

from kinesics.errors import KinesicsError, NotFittedError
from kinesics.learn._state import params_array, read_params
from kinesics.learn.mi import entropy, joint_labels, mutual_information

_RULES = ("paper", "greedy")
_FORMAT = 1
#: Random circular shifts of the chance baseline, the one default of every caller (training,
#: ``kinesics quantize``, the evaluation).
DEFAULT_N_SHIFTS = 50


# ---------------------------------------------------------------------------- n log n table
@lru_cache(maxsize=4)
def _nlogn_table(T: int) -> np.ndarray:
    n = np.arange(T + 1, dtype=float)
    out = np.zeros(T + 1)
    out[1:] = n[1:] * np.log2(n[1:])
    out.setflags(write=False)
    return out


def _check_codes(codes: np.ndarray, T: int, n_codes: int | None) -> tuple[np.ndarray, int]:
    codes = np.asarray(codes)
    if codes.shape != (T,):
        raise KinesicsError(f"codes must have shape ({T},) like the values, got {codes.shape}")
    if codes.dtype.kind not in "iu":
        raise KinesicsError(f"codes must be integers, got dtype {codes.dtype}")
    if T and codes.min() < 0:
        raise KinesicsError("codes must be nonnegative integers")
    k = int(codes.max()) + 1 if T else 1
    if n_codes is None:
        n_codes = k
    elif k > n_codes:
        raise KinesicsError(f"codes go up to {k - 1} but n_codes is {n_codes}")
    return codes.astype(np.int64, copy=False), int(n_codes)


class _SortedValues:
    """One dimension's values sorted once; cuts are positions in the sorted order."""

    def __init__(self, values: np.ndarray):
        v = np.asarray(values, dtype=float)
        if v.ndim != 1 or v.size == 0:
            raise KinesicsError(f"values must be a non-empty 1-D array, got shape {v.shape}")
        if not np.all(np.isfinite(v)):
            raise KinesicsError("values hold NaN or infinity; audio features must be finite")
        self.T = v.size
        self.order = np.argsort(v, kind="stable")
        self.sorted = v[self.order]
        # a cut at sorted position n (groups [0, n) low) is allowed only between distinct values
        self.cuts = np.flatnonzero(self.sorted[1:] != self.sorted[:-1]) + 1
        self.G = self.cuts.size + 1  # number of distinct values

    def threshold(self, cut: int) -> float:
        """Threshold of a cut at sorted position ``cut``: strictly between its two values."""
        lo, hi = self.sorted[cut - 1], self.sorted[cut]
        t = lo / 2.0 + hi / 2.0
        return float(t) if lo < t <= hi else float(hi)

    def search(self, codes: np.ndarray, n_codes: int, n_cuts: int) -> tuple[np.ndarray, float]:
        """Greedy best cuts for codes aligned with the *unsorted* values.

        Returns the cuts (sorted positions in ``(0, T)``) and the MI in bits.
        """
        return self.search_sorted(codes[self.order], n_codes, n_cuts)

    def search_sorted(self, cs: np.ndarray, K: int, n_cuts: int) -> tuple[np.ndarray, float]:
        """As :meth:`search` with the codes already in sorted-value order.

        With ``L_k(n)`` the count of code ``k`` among the first ``n`` sorted frames,
        ``sum_k L_k log L_k`` grows by ``g(r_i) = (r_i + 1) log(r_i + 1) - r_i log r_i`` when frame
        ``i`` (the ``r_i``-th of its code so far) joins the low side, so its value at every
        ``n`` is one cumulative sum over frames; the high side likewise from the other end.
        ``O(T)`` per cut after one stable (radix) sort of the codes; no ``(T, K)`` table.
        """
        T = self.T
        tab = _nlogn_table(T)
        if self.G < 2 or n_cuts < 1:
            return np.zeros(0, dtype=np.int64), 0.0
        key = cs.astype(np.int16) if K <= np.iinfo(np.int16).max else cs
        by_code = np.argsort(key, kind="stable")
        n_k = np.bincount(cs, minlength=K)
        first = np.concatenate(([0], np.cumsum(n_k)[:-1]))
        rank = np.empty(T, dtype=np.int64)  # occurrence index of each frame within its code
        rank[by_code] = np.arange(T) - np.repeat(first, n_k)
        bounds = np.array([0, T], dtype=np.int64)
        seg_f = np.array([tab[n_k].sum() - tab[T]])  # f(seg) = sum_k n log n - n_seg log n_seg
        base = tab[T] - tab[n_k].sum()
        cand = self.cuts
        for _ in range(n_cuts):
            if cand.size == 0:
                break
            if bounds.size == 2:
                r, n_seg = rank, n_k[cs]
            else:
                seg = np.repeat(np.arange(bounds.size - 1), np.diff(bounds))
                counts = np.bincount(seg * K + cs, minlength=(bounds.size - 1) * K)
                counts = counts.reshape(-1, K)
                before = np.cumsum(counts, axis=0) - counts
                r = rank - before[seg, cs]
                n_seg = counts[seg, cs]
            cl = np.zeros(T + 1)
            np.cumsum(tab[r + 1] - tab[r], out=cl[1:])
            q = n_seg - 1 - r  # occurrences of the same code after this frame in its segment
            ch = np.zeros(T + 1)
            np.cumsum(tab[q + 1] - tab[q], out=ch[1:])
            s = np.searchsorted(bounds, cand, side="right") - 1
            lo, hi = bounds[s], bounds[s + 1]
            f_low = cl[cand] - cl[lo] - tab[cand - lo]
            f_high = ch[hi] - ch[cand] - tab[hi - cand]
            gain = f_low + f_high - seg_f[s]
            i = int(np.argmax(gain))
            j = int(s[i])
            bounds = np.insert(bounds, j + 1, cand[i])
            seg_f = np.concatenate((seg_f[:j], [f_low[i], f_high[i]], seg_f[j + 1:]))
            cand = np.delete(cand, i)
        mi = max(float((seg_f.sum() + base) / T), 0.0)
        return bounds[1:-1].copy(), mi


def best_thresholds(values: np.ndarray, codes: np.ndarray, n_codes: int | None = None,
                    n_levels: int = 2) -> tuple[np.ndarray, float]:
    """Thresholds of one dimension maximising ``I(codes; level(values))``, greedily.

    Parameters
    ----------
    values : ndarray, shape (T,)
        One audio dimension (finite).
    codes : ndarray of int, shape (T,)
        Motion codes in ``[0, n_codes)``.
    n_codes : int, optional
        Number of codes (default ``codes.max() + 1``).
    n_levels : int
        Levels wanted; ``n_levels - 1`` thresholds, the first the exact optimum, each further
        one the best given the previous ones. Fewer come back when the data has fewer distinct
        values.

    Returns
    -------
    thresholds : ndarray, shape (<= n_levels - 1,)
        Sorted; a value ``a`` is at level ``#{t : a >= t}`` (``a < t`` goes low). Empty for a
        constant dimension.
    mi : float
        ``I(m; a)`` in bits at these thresholds (0 for a constant dimension).
    """
    if n_levels < 1:
        raise KinesicsError(f"n_levels must be at least 1, got {n_levels}")
    sv = _SortedValues(values)
    codes, K = _check_codes(codes, sv.T, n_codes)
    cuts, mi = sv.search(codes, K, n_levels - 1)
    return np.array([sv.threshold(c) for c in np.sort(cuts)]), mi


def best_threshold(values: np.ndarray, codes: np.ndarray,
                   n_codes: int | None = None) -> tuple[float | None, float]:
    """The single threshold maximising ``I(codes; values >= t)`` by exhaustive search.

    Parameters
    ----------
    values : ndarray, shape (T,)
    codes : ndarray of int, shape (T,)
    n_codes : int, optional

    Returns
    -------
    threshold : float or None
        Strictly between two consecutive distinct data values (``a < threshold`` is low);
        ``None`` for a constant dimension, which cannot be cut.
    mi : float
        Mutual information in bits (0.0 for a constant dimension).
    """
    thr, mi = best_thresholds(values, codes, n_codes, 2)
    return (float(thr[0]) if thr.size else None), mi


def levels_of(values: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """Level ``#{t in thresholds : value >= t}`` of each value, int64, same shape as values."""
    return np.searchsorted(np.asarray(thresholds, dtype=float), np.asarray(values, dtype=float),
                           side="right").astype(np.int64)


# ---------------------------------------------------------------------------- shifts
def _take_bounds(groups: np.ndarray | None, T: int) -> np.ndarray:
    """Start offsets of contiguous takes, shape (n_takes + 1,)."""
    if groups is None:
        return np.array([0, T], dtype=np.int64)
    g = np.asarray(groups)
    if g.shape != (T,):
        raise KinesicsError(f"groups must have one label per frame, shape ({T},), got {g.shape}")
    change = np.flatnonzero(g[1:] != g[:-1]) + 1
    return np.concatenate(([0], change, [T])).astype(np.int64)


def shift_permutations(bounds: np.ndarray, n_shifts: int, min_shift: int,
                       seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Circular shifts within takes, as index arrays.

    Parameters
    ----------
    bounds : ndarray of int, shape (n_takes + 1,)
        Take start offsets (``bounds[-1] = T``).
    n_shifts : int
    min_shift : int
        Smallest shift in frames, both ways (a take of length ``L`` is shifted by
        ``s in [m, L - m]`` with ``m = min(min_shift, L // 2)``), so that the slow
        autocorrelation of both streams does not leak into the baseline.
    seed : int

    Returns
    -------
    shifts : ndarray of int64, shape (n_shifts, n_takes)
        Shift of every take in every draw (audio frame ``i`` meets motion frame ``i + s``,
        circularly inside its take).
    lengths : ndarray of int64, shape (n_takes,)
    """
    rng = np.random.default_rng(seed)
    lengths = np.diff(bounds)
    m = np.minimum(min_shift, lengths // 2)
    lo, hi = m, lengths - m
    shifts = lo[None, :] + np.floor(
        rng.random((n_shifts, lengths.size)) * (hi - lo + 1)[None, :]).astype(np.int64)
    shifts = np.minimum(shifts, np.maximum(hi, lo)[None, :])
    return shifts, lengths


def _shifted_index(bounds: np.ndarray, shifts_row: np.ndarray) -> np.ndarray:
    """Index ``p`` with audio frame ``i`` paired with motion frame ``p[i]`` (same take)."""
    T = int(bounds[-1])
    lengths = np.diff(bounds)
    take = np.repeat(np.arange(lengths.size), lengths)
    local = np.arange(T) - bounds[take]
    return bounds[take] + (local + shifts_row[take]) % np.maximum(lengths[take], 1)


# ---------------------------------------------------------------------------- the quantizer
class MIQuantizer:
    """Discretise audio features by the thresholds that tell most about the motion codes.

    Parameters
    ----------
    n_levels : int
        Levels per audio dimension (2 in the paper: one threshold); more use greedy extra
        thresholds.
    margin : float
        The paper's rule (``rule="paper"``): let ``I1`` be the MI of the best single dimension
        and ``I2`` the joint MI ``I(m; (a_p, a_i))`` of the best pitch dimension together with the
        best intensity dimension (names starting with ``"pitch"`` and ``"intensity"``; each the
        best of its kind on its own). The single dimension is chosen when
        ``I1 >= (1 - margin) * I2``, i.e. when it gives up at most a share ``margin`` of the
        pair's information; otherwise the pair. ``margin = 0`` takes the pair unless it adds
        nothing, ``margin = 1`` always the single dimension. When no non-constant pitch or
        intensity dimension exists, the single dimension is chosen.
    n_dims : int or None
        Beyond the paper: select this many dimensions greedily (whatever ``rule``), each new one
        the one that maximises the joint MI of the selection with the thresholds each dimension
        got alone; the first is the best single dimension. ``None``: ``rule`` decides.
    rule : {"paper", "greedy"}
        ``"paper"``: the rule described under ``margin`` (used when ``n_dims`` is None).
        ``"greedy"``: greedy selection of ``n_dims`` (default 2) dimensions.
    n_shifts : int
        Random circular shifts for the chance baseline (0: no baseline, NaN in the table).
    min_shift_frames : int
        Smallest shift in frames (default 60: 2 s at 30 fps; see :func:`shift_permutations`).
    seed : int
        Seed of the shifts.
    chance_corrected : bool
        Beyond the paper: apply the paper's rule to MI minus its chance mean (``I1 - c1 >=
        (1 - margin) (I2 - c2)``). The plug-in MI of a pair has four cells per code instead of
        two, so it is biased upwards and the raw rule favours the pair even on noise; the
        correction removes that bias (and any slow-autocorrelation leak). Needs ``n_shifts``.

    Attributes
    ----------
    names_ : tuple of str, length D
    n_features_in_ : int
    mi_ : ndarray, shape (D,)
        MI in bits of every dimension at its own best thresholds.
    all_thresholds_ : list of ndarray
        Thresholds of every dimension (empty for a constant one).
    constant_ : ndarray of bool, shape (D,)
    chance_mean_, chance_p95_ : ndarray, shape (D,)
        Mean and 95th percentile of the MI after shifting (threshold re-optimised per shift).
    code_entropy_ : float
        ``H(m)`` in bits: the most any audio feature could tell.
    selected_ : ndarray of int64, shape (S,)
        Selected dimension indices.
    selected_names_ : tuple of str
    thresholds_ : list of ndarray
        Sorted thresholds of each selected dimension.
    n_levels_ : ndarray of int64, shape (S,)
        Levels of each selected dimension (``len(thresholds) + 1``).
    n_combinations_ : int
        Number of feature vectors ``n_f = prod(n_levels_)``.
    combinations_ : ndarray of int64, shape (n_f, S)
        Row ``f`` is the levels of feature vector ``f`` (last dimension fastest).
    selection_ : str
        ``"single"``, ``"pitch+intensity"`` or ``"greedy"``.
    joint_mi_, joint_chance_mean_, joint_chance_p95_ : float
        MI in bits of the selected combination and its shifted baseline (thresholds
        re-optimised per shift, selection kept).
    pair_, pair_mi_, pair_chance_mean_ : ndarray (2,), float, float
        The best pitch and the best intensity dimension, their joint MI and its chance mean
        (``[-1, -1]`` and NaN without such a pair).
    mi_table_ : dict
        All of the above as plain JSON-ready values.
    """

    def __init__(self, n_levels: int = 2, margin: float = 0.1, n_dims: int | None = None,
                 rule: str = "paper", n_shifts: int = DEFAULT_N_SHIFTS,
                 min_shift_frames: int = 60, seed: int = 0,
                 chance_corrected: bool = False):
        self.n_levels = n_levels
        self.margin = margin
        self.n_dims = n_dims
        self.rule = rule
        self.n_shifts = n_shifts
        self.min_shift_frames = min_shift_frames
        self.seed = seed
        self.chance_corrected = chance_corrected

    def get_params(self) -> dict:
        """The constructor parameters (JSON-serialisable)."""
        return {"n_levels": self.n_levels, "margin": self.margin, "n_dims": self.n_dims,
                "rule": self.rule, "n_shifts": self.n_shifts,
                "min_shift_frames": self.min_shift_frames,
                "seed": self.seed, "chance_corrected": bool(self.chance_corrected)}

    def _check_params(self) -> None:
        if not isinstance(self.n_levels, int | np.integer) or self.n_levels < 2:
            raise KinesicsError(f"n_levels must be an integer >= 2, got {self.n_levels!r}")
        if not (np.isfinite(self.margin) and 0.0 <= self.margin <= 1.0):
            raise KinesicsError(f"margin must be in [0, 1], got {self.margin!r}")
        if self.rule not in _RULES:
            raise KinesicsError(f"rule must be one of {_RULES}, got {self.rule!r}")
        if self.n_dims is not None and (not isinstance(self.n_dims, int | np.integer)
                                        or self.n_dims < 1):
            raise KinesicsError(f"n_dims must be a positive integer, got {self.n_dims!r}")
        if self.n_shifts < 0 or self.min_shift_frames < 0:
            raise KinesicsError("n_shifts and min_shift_frames must be nonnegative")
        if self.chance_corrected and self.n_shifts < 1:
            raise KinesicsError("chance_corrected=True compares MI minus its chance baseline: "
                                "it needs n_shifts >= 1")

    # ------------------------------------------------------------------ fitting
    def fit(self, features: np.ndarray, codes: np.ndarray, names: Sequence[str] | None = None,
            groups: np.ndarray | None = None, n_codes: int | None = None) -> MIQuantizer:
        """Find thresholds, chance baselines and the selection.

        Parameters
        ----------
        features : ndarray, shape (T, D)
            Audio features per motion frame (finite).
        codes : ndarray of int, shape (T,)
            Motion code of each frame (:class:`kinesics.learn.MotionCodes`).
        names : sequence of str, length D, optional
            Dimension names (default ``"dim0"``, ...); the paper's rule needs names starting
            with ``"pitch"`` and ``"intensity"`` to form its pair.
        groups : ndarray, shape (T,), optional
            Take label of every frame, takes contiguous: chance shifts stay inside each take.
        n_codes : int, optional
            Number of codes (default ``codes.max() + 1``).

        Returns
        -------
        self
        """
        self._check_params()
        X = np.asarray(features, dtype=float)
        if X.ndim != 2 or X.shape[0] == 0 or X.shape[1] == 0:
            raise KinesicsError(f"features must have shape (T, D) with T, D > 0, got {X.shape}")
        T, D = X.shape
        codes, K = _check_codes(codes, T, n_codes)
        names = tuple(f"dim{d}" for d in range(D)) if names is None else tuple(map(str, names))
        if len(names) != D:
            raise KinesicsError(f"{len(names)} names for {D} feature dimensions")
        if not np.all(np.isfinite(X)):
            bad = names[int(np.flatnonzero(~np.all(np.isfinite(X), axis=0))[0])]
            raise KinesicsError(f"feature {bad!r} holds NaN or infinity; features must be finite")
        n_cuts = int(self.n_levels) - 1
        sorted_dims = [_SortedValues(X[:, d]) for d in range(D)]
        thr, mi = [], np.zeros(D)
        for d, sv in enumerate(sorted_dims):
            cuts, mi[d] = sv.search(codes, K, n_cuts)
            thr.append(np.array([sv.threshold(c) for c in np.sort(cuts)]))
        constant = np.array([sv.G < 2 for sv in sorted_dims])
        if constant.all():
            raise KinesicsError("every audio feature dimension is constant over the capture "
                                f"({', '.join(names)}): there is nothing to quantize; check "
                                "that the takes' audio holds speech")
        levels = np.stack([levels_of(X[:, d], thr[d]) for d in range(D)], axis=1)
        nlev = np.array([t.size + 1 for t in thr], dtype=np.int64)

        def joint(dims: Sequence[int], lv: np.ndarray = levels, c: np.ndarray = codes) -> float:
            dims = list(dims)
            return mutual_information(joint_labels(lv[:, dims], nlev[dims]), c)

        # ---- selection
        ok = np.flatnonzero(~constant)
        best = int(ok[np.argmax(mi[ok])])
        pitch = [d for d in ok if names[d].lower().startswith("pitch")]
        inten = [d for d in ok if names[d].lower().startswith("intensity")]
        pair, pair_mi = np.array([-1, -1], dtype=np.int64), float("nan")
        if pitch and inten:
            p = int(pitch[int(np.argmax(mi[pitch]))])
            q = int(inten[int(np.argmax(mi[inten]))])
            pair, pair_mi = np.array([p, q], dtype=np.int64), joint([p, q])
        greedy = not (self.rule == "paper" and self.n_dims is None)
        if greedy:
            k = min(int(self.n_dims or 2), ok.size)
            selected = [best]
            while len(selected) < k:
                rest = [d for d in ok if d not in selected]
                scores = [joint(selected + [d]) for d in rest]
                selected.append(int(rest[int(np.argmax(scores))]))

        # ---- chance baseline (per dimension, and for the multi-dimension candidates)
        sets: dict[str, list[int]] = {}
        if pair[0] >= 0:
            sets["pair"] = [int(pair[0]), int(pair[1])]
        if greedy:
            sets["greedy"] = list(selected)
        nan = np.full(D, np.nan)
        chance_mean, chance_p95 = nan.copy(), nan.copy()
        set_chance = {name: np.full(1, np.nan) for name in sets}
        shift_mi = np.full((1, D), np.nan)
        if self.n_shifts > 0:
            bounds = _take_bounds(groups, T)
            shifts, _ = shift_permutations(bounds, int(self.n_shifts),
                                           int(self.min_shift_frames),
                                           int(self.seed))
            shift_mi = np.zeros((shifts.shape[0], D))
            set_chance = {name: np.zeros(shifts.shape[0]) for name in sets}
            need = sorted({d for dims in sets.values() for d in dims})
            for r in range(shifts.shape[0]):
                cs = codes[_shifted_index(bounds, shifts[r])]
                lv = {}
                for d, sv in enumerate(sorted_dims):
                    cuts, shift_mi[r, d] = sv.search(cs, K, n_cuts)
                    if d in need:
                        lv[d] = levels_of(X[:, d], [sv.threshold(c) for c in np.sort(cuts)])
                for name, dims in sets.items():
                    lab = joint_labels(np.stack([lv[d] for d in dims], axis=1), nlev[dims])
                    set_chance[name][r] = mutual_information(lab, cs)
            chance_mean = shift_mi.mean(axis=0)
            chance_p95 = np.percentile(shift_mi, 95, axis=0)

        # ---- the paper's rule
        pair_chance = float(set_chance["pair"].mean()) if "pair" in sets else float("nan")
        if greedy:
            selection, sel_chance = "greedy", set_chance["greedy"]
        else:
            single_v, pair_v = mi[best], pair_mi
            if self.chance_corrected:
                single_v, pair_v = mi[best] - chance_mean[best], pair_mi - pair_chance
            if pair[0] < 0 or single_v >= (1.0 - self.margin) * pair_v:
                selected, selection, sel_chance = [best], "single", shift_mi[:, best]
            else:
                selected, selection = [int(pair[0]), int(pair[1])], "pitch+intensity"
                sel_chance = set_chance["pair"]
        self.names_ = names
        self.n_features_in_ = D
        self.mi_ = mi
        self.all_thresholds_ = thr
        self.constant_ = constant
        self.code_entropy_ = entropy(codes)
        self.pair_ = pair
        self.pair_mi_ = pair_mi
        self.pair_chance_mean_ = pair_chance
        self.selection_ = selection
        self._set_selection(np.array(selected, dtype=np.int64))
        self.joint_mi_ = joint(selected)
        self.chance_mean_, self.chance_p95_ = chance_mean, chance_p95
        self.joint_chance_mean_ = float(np.mean(sel_chance))
        self.joint_chance_p95_ = float(np.percentile(sel_chance, 95))
        self.mi_table_ = self._table()
        return self

    def _set_selection(self, selected: np.ndarray) -> None:
        self.selected_ = selected
        self.selected_names_ = tuple(self.names_[d] for d in selected)
        self.thresholds_ = [self.all_thresholds_[d].copy() for d in selected]
        self.n_levels_ = np.array([t.size + 1 for t in self.thresholds_], dtype=np.int64)
        self.n_combinations_ = int(np.prod(self.n_levels_)) if selected.size else 1
        self.combinations_ = np.array(list(product(*[range(n) for n in self.n_levels_])),
                                      dtype=np.int64).reshape(self.n_combinations_,
                                                              selected.size)

    # ------------------------------------------------------------------ use
    def _check_fitted(self) -> None:
        if not hasattr(self, "selected_"):
            raise NotFittedError("this MIQuantizer is not fitted yet: call fit(features, codes, "
                                 "names) first (or build it with MIQuantizer.from_arrays)")

    def transform(self, features: np.ndarray) -> np.ndarray:
        """Levels of the selected dimensions, shape ``(T, S)`` int64, from ``(T, D)`` features.

        A single frame ``(D,)`` is accepted and gives ``(1, S)``.
        """
        self._check_fitted()
        X = np.asarray(features, dtype=float)
        if X.ndim == 1:
            X = X[None, :]
        if X.ndim != 2 or X.shape[1] != self.n_features_in_:
            raise KinesicsError(f"features must have shape (T, {self.n_features_in_}) "
                                f"({', '.join(self.names_)}), got {np.shape(features)}")
        if not np.all(np.isfinite(X[:, self.selected_])):
            raise KinesicsError("features hold NaN or infinity in a selected dimension")
        out = np.empty((X.shape[0], self.selected_.size), dtype=np.int64)
        for s, (d, t) in enumerate(zip(self.selected_, self.thresholds_, strict=True)):
            out[:, s] = levels_of(X[:, d], t)
        return out

    def encode(self, levels: np.ndarray) -> np.ndarray:
        """Combination index ``f`` in ``[0, n_combinations_)`` of level rows ``(T, S)``."""
        self._check_fitted()
        lv = np.asarray(levels)
        if lv.ndim == 1:
            lv = lv[None, :]
        if lv.ndim != 2 or lv.shape[1] != self.selected_.size:
            raise KinesicsError(f"levels must have shape (T, {self.selected_.size}), "
                                f"got {np.shape(levels)}")
        if lv.size and (lv.min() < 0 or np.any(lv.max(axis=0) >= self.n_levels_)):
            raise KinesicsError(f"levels out of range: dimension s takes 0..n_levels_[s] - 1 "
                                f"with n_levels_ = {self.n_levels_.tolist()}")
        return joint_labels(lv, self.n_levels_)

    def decode(self, index: np.ndarray) -> np.ndarray:
        """Levels ``(T, S)`` of combination indices ``(T,)`` (inverse of :meth:`encode`)."""
        self._check_fitted()
        idx = np.asarray(index, dtype=np.int64).reshape(-1)
        if idx.size and (idx.min() < 0 or idx.max() >= self.n_combinations_):
            raise KinesicsError(f"combination index out of range [0, {self.n_combinations_})")
        return self.combinations_[idx]

    def encode_features(self, features: np.ndarray) -> np.ndarray:
        """``encode(transform(features))``: combination index per frame, shape ``(T,)``."""
        return self.encode(self.transform(features))

    # ------------------------------------------------------------------ report
    def _table(self) -> dict:
        """Every dimension's thresholds, MI and chance baseline, and the selection (JSON-ready)."""

        def num(x: float) -> float | None:
            return None if not np.isfinite(x) else float(x)

        sel = set(self.selected_.tolist())
        dims = [{
            "index": d, "name": self.names_[d],
            "thresholds": [float(t) for t in self.all_thresholds_[d]],
            "mi_bits": float(self.mi_[d]),
            "chance_mean_bits": num(self.chance_mean_[d]),
            "chance_p95_bits": num(self.chance_p95_[d]),
            "above_chance": (None if not np.isfinite(self.chance_p95_[d])
                             else bool(self.mi_[d] > self.chance_p95_[d])),
            "constant": bool(self.constant_[d]),
            "selected": d in sel,
        } for d in range(self.n_features_in_)]
        return {
            "code_entropy_bits": float(self.code_entropy_),
            "dimensions": dims,
            "selection": {
                "rule": self.rule, "kind": self.selection_, "margin": float(self.margin),
                "dims": [int(d) for d in self.selected_],
                "names": list(self.selected_names_),
                "thresholds": [[float(t) for t in th] for th in self.thresholds_],
                "n_combinations": self.n_combinations_,
                "joint_mi_bits": float(self.joint_mi_),
                "joint_chance_mean_bits": num(self.joint_chance_mean_),
                "joint_chance_p95_bits": num(self.joint_chance_p95_),
                "pair": [int(d) for d in self.pair_] if self.pair_[0] >= 0 else None,
                "pair_mi_bits": num(self.pair_mi_),
                "pair_chance_mean_bits": num(self.pair_chance_mean_),
                "chance_corrected": bool(self.chance_corrected),
            },
        }

    # ------------------------------------------------------------------ saving
    def to_arrays(self) -> dict[str, np.ndarray]:
        """The fitted state as plain arrays (no objects; for ``fileio.save_archive``)."""
        self._check_fitted()
        counts = np.array([t.size for t in self.all_thresholds_], dtype=np.int64)
        flat = (np.concatenate(self.all_thresholds_) if counts.sum()
                else np.zeros(0))
        return {
            "params": params_array(_FORMAT, self.get_params()),
            "names": np.array(self.names_, dtype=str),
            "selected": self.selected_.copy(),
            "selection": np.array(self.selection_),
            "thresholds_flat": flat.astype(float),
            "thresholds_count": counts,
            "mi": self.mi_.copy(),
            "constant": self.constant_.copy(),
            "chance_mean": self.chance_mean_.copy(),
            "chance_p95": self.chance_p95_.copy(),
            "code_entropy": np.array(self.code_entropy_),
            "joint": np.array([self.joint_mi_, self.joint_chance_mean_, self.joint_chance_p95_]),
            "pair": self.pair_.copy(),
            "pair_mi": np.array(self.pair_mi_),
            "pair_chance_mean": np.array(self.pair_chance_mean_),
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> MIQuantizer:
        """Rebuild a fitted quantizer from :meth:`to_arrays` output."""
        params = read_params(arrays, ["names", "selected", "thresholds_flat",
                                      "thresholds_count", "mi"], _FORMAT, "quantizer")
        if "min_shift" in params:  # files written before the parameter said its unit
            params["min_shift_frames"] = params.pop("min_shift")
        self = cls(**params)
        names = tuple(str(n) for n in np.asarray(arrays["names"]).reshape(-1))
        D = len(names)
        counts = np.asarray(arrays["thresholds_count"], dtype=np.int64)
        flat = np.asarray(arrays["thresholds_flat"], dtype=float)
        selected = np.asarray(arrays["selected"], dtype=np.int64).reshape(-1)
        if (counts.shape != (D,) or counts.sum() != flat.size or np.any(selected < 0)
                or np.any(selected >= D)):
            raise KinesicsError("quantizer arrays have inconsistent shapes")
        self.names_ = names
        self.n_features_in_ = D
        self.all_thresholds_ = np.split(flat, np.cumsum(counts)[:-1])
        self.mi_ = np.asarray(arrays["mi"], dtype=float)
        nan = np.full(D, np.nan)
        self.constant_ = np.asarray(arrays.get("constant", counts == 0), dtype=bool)
        self.chance_mean_ = np.asarray(arrays.get("chance_mean", nan), dtype=float)
        self.chance_p95_ = np.asarray(arrays.get("chance_p95", nan), dtype=float)
        self.code_entropy_ = float(arrays.get("code_entropy", np.nan))
        j = np.asarray(arrays.get("joint", [np.nan] * 3), dtype=float)
        self.joint_mi_, self.joint_chance_mean_, self.joint_chance_p95_ = map(float, j)
        self.pair_ = np.asarray(arrays.get("pair", [-1, -1]), dtype=np.int64)
        self.pair_mi_ = float(arrays.get("pair_mi", np.nan))
        self.pair_chance_mean_ = float(arrays.get("pair_chance_mean", np.nan))
        self.selection_ = str(arrays.get("selection", "single"))
        self._set_selection(selected)
        self.mi_table_ = self._table()
        return self
