"""Choice rules: how a listener session picks the next edge at a node (method step 6).

A rule sees the edges leaving the current node and their scores ``p_t V[e, f]`` under the
current feature combination ``f`` (for a continuation ``p_t = 1``, so its score is its value)
and returns the edge to play and the probability it had. Each rule also gives, vectorised over
nodes and combinations, the probability of taking the best-scoring edge, which the value
function needs for the expected value of the next choice (``<V*>``), so that the look-ahead
plans with the rule the character actually uses.

Rules
-----
:class:`RatioRule`
    The paper's rule: the best edge with probability ``P_max = s_best / (s_best + s_cont)``,
    else the continuation; with ``power`` != 1 both scores are raised to that power first
    (beyond the paper: 1 is the printed rule, larger values approach always taking the
    better one). Defined for any sign (see :func:`kinesics.learn.value.choice_probability`).
:class:`ArgmaxRule`
    Always the best-scoring edge (ties broken at random).
:class:`RandomRule`
    A random walk: every out-edge equally likely, whatever the values.

Rules are small frozen objects; :func:`rule_from_dict` rebuilds one from :meth:`to_dict`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from kinesics.errors import KinesicsError
from kinesics.learn.value import choice_probability

__all__ = ["ArgmaxRule", "ChoiceRule", "RandomRule", "RatioRule", "rule_from_dict"]


class ChoiceRule:
    """Base of the choice rules (see the module notes)."""

    name: ClassVar[str] = "rule"
    #: False for rules that ignore the values (the random walk).
    uses_values: ClassVar[bool] = True

    def choose(self, scores: np.ndarray, cont: int, rng: np.random.Generator
               ) -> tuple[int, float]:
        """Pick one of the out-edges.

        Parameters
        ----------
        scores : ndarray, shape (n,)
            ``p_t V[e, f]`` of each out-edge of the node, in the node's out-edge order.
        cont : int
            Position of the continuation edge in ``scores``, or -1 (none).
        rng : numpy Generator
            The session's randomness.

        Returns
        -------
        position : int
            Index into ``scores`` of the chosen edge.
        probability : float
            The probability the rule gave that choice.
        """
        raise NotImplementedError

    def p_best(self, best: np.ndarray, cont: np.ndarray) -> np.ndarray:
        """Probability of taking the best-scoring edge (score ``best``) rather than the
        continuation (score ``cont``), elementwise; in [0, 1]."""
        raise NotImplementedError

    def to_dict(self) -> dict[str, Any]:
        """Name and parameters (JSON-ready)."""
        return {"name": self.name}


@dataclass(frozen=True)
class RatioRule(ChoiceRule):
    """The paper's ratio rule, optionally sharpened by ``power`` (1 = as printed)."""

    power: float = 1.0
    name: ClassVar[str] = "ratio"

    def __post_init__(self) -> None:
        p = self.power
        if isinstance(p, bool) or not isinstance(p, int | float) or not np.isfinite(p) or p <= 0:
            raise KinesicsError(f"the ratio rule's power must be a positive number, got {p!r}")

    def choose(self, scores, cont, rng):
        i = int(np.argmax(scores))
        if cont < 0 or i == cont:
            return i, 1.0
        p = _ratio(float(scores[i]), float(scores[cont]), float(self.power))
        return (i, p) if rng.random() < p else (cont, 1.0 - p)

    def p_best(self, best, cont):
        return choice_probability(best, cont, self.power)

    def to_dict(self):
        return {"name": self.name, "power": float(self.power)}


@dataclass(frozen=True)
class ArgmaxRule(ChoiceRule):
    """Always the best-scoring edge; exact ties are broken uniformly at random."""

    name: ClassVar[str] = "argmax"
    #: p_best is 1 everywhere: the expectation over a node's choice is its best edge's value
    always_best: ClassVar[bool] = True

    def choose(self, scores, cont, rng):
        top = np.flatnonzero(scores == scores.max())
        i = int(top[0]) if len(top) == 1 else int(top[rng.integers(len(top))])
        return i, 1.0 / len(top)

    def p_best(self, best, cont):
        return np.ones(np.broadcast(np.asarray(best), np.asarray(cont)).shape)


@dataclass(frozen=True)
class RandomRule(ChoiceRule):
    """A random walk: each out-edge with probability 1 / out-degree."""

    name: ClassVar[str] = "random"
    uses_values: ClassVar[bool] = False

    def choose(self, scores, cont, rng):
        n = len(scores)
        return int(rng.integers(n)), 1.0 / n

    def p_best(self, best, cont):
        raise KinesicsError("the random rule ignores values; it has no expectation to plan with")


_RULES: dict[str, type[ChoiceRule]] = {c.name: c for c in (RatioRule, ArgmaxRule, RandomRule)}


def rule_from_dict(d: dict[str, Any]) -> ChoiceRule:
    """Inverse of :meth:`ChoiceRule.to_dict`."""
    if not isinstance(d, dict) or d.get("name") not in _RULES:
        raise KinesicsError(f"unknown choice rule {d!r}: expected one of {', '.join(_RULES)}")
    params = {k: v for k, v in d.items() if k != "name"}
    try:
        return _RULES[d["name"]](**params)
    except TypeError as exc:
        raise KinesicsError(f"choice rule {d['name']!r}: bad parameters {params} ({exc})") \
            from None


def _ratio(best: float, cont: float, power: float) -> float:
    """:func:`kinesics.learn.value.choice_probability` for two Python floats (the per-decision
    hot path; a test checks that both agree)."""
    sb, sc = max(best, 0.0), max(cont, 0.0)
    if power != 1.0:
        m = max(sb, sc)
        if m > 0:
            sb, sc = (sb / m) ** power, (sc / m) ** power
    tot = sb + sc
    if tot > 0:
        return sb / tot
    return 1.0 if best > cont else 0.0 if best < cont else 0.5
