"""Scoring: score vectors ranked as a lexicographic semiorder.

Scores are compared in priority order; two values closer than the score's tolerance tie and
the comparison falls through to the next score. Because such ties are not transitive (0 ~ 0.5
~ 1.0 but 0 < 1.0 with tolerance 0.62, and cycles are possible), candidates are ordered by
how many others beat them: well defined whatever the order of the input.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass
from typing import Iterable, Mapping, Sequence


@dataclass(frozen=True)
class Score:
    key: str  # metric name, e.g. "driven_lanedir_consec"
    higher_is_better: bool
    tolerance: float  # in the metric's unit; differences up to this tie

    def __post_init__(self):
        if not (isinstance(self.tolerance, (int, float)) and self.tolerance >= 0 and math.isfinite(self.tolerance)):
            raise ValueError(f"score {self.key!r}: tolerance must be a finite number >= 0, not {self.tolerance!r}")


def aido_lf_scores(tile_size: float = 0.585) -> tuple[Score, ...]:
    """AI-DO lane following's scores (on episode medians), in this library's units.

    The challenge's deviation-center-line tolerance is 0.01 tile-units*s; ours is metres*s.
    """
    return (
        Score("driven_lanedir_consec", True, 0.62),
        Score("survival_time", True, 2.0),
        Score("deviation-center-line", False, 0.01 * tile_size),
        Score("in-drivable-lane", False, 0.2),
    )


def _value(candidate: str, values: Mapping[str, float], key: str) -> float:
    if key not in values:
        raise ValueError(f"candidate {candidate!r} has no score {key!r}")
    v = values[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"candidate {candidate!r}: score {key!r} must be a number, not {v!r}")
    return float(v)


def compare(a: Mapping[str, float], b: Mapping[str, float], scores: Sequence[Score]) -> int:
    """1 if ``a`` ranks above ``b``, -1 if below, 0 if every score ties within its tolerance.

    A missing (NaN) value loses to any number and ties with another NaN.
    """
    for score in scores:
        x, y = _value("a", a, score.key), _value("b", b, score.key)
        if math.isnan(x) or math.isnan(y):
            if math.isnan(x) and math.isnan(y):
                continue
            return -1 if math.isnan(x) else 1
        if abs(x - y) <= score.tolerance:
            continue
        better = x > y if score.higher_is_better else x < y
        return 1 if better else -1
    return 0


@dataclass(frozen=True)
class Ranked:
    name: str
    rank: int  # 1 = best; candidates with the same rank tie
    scores: dict[str, float]


def rank(candidates: Mapping[str, Mapping[str, float]], scores: Sequence[Score]) -> list[Ranked]:
    """Candidates (name -> score values) best first.

    A candidate's rank is 1 + the number of candidates beaten by fewer others than it, so
    candidates beaten equally often tie (three that beat each other in a cycle all rank 1).
    Within a rank, candidates are listed by their raw values in priority order, then by name.
    """
    names = list(candidates)
    for name in names:
        for score in scores:
            _value(name, candidates[name], score.key)
    beaten_by = {n: sum(compare(candidates[o], candidates[n], scores) > 0 for o in names if o != n) for n in names}

    def raw_order(name: str):
        vals = []
        for s in scores:
            v = float(candidates[name][s.key])
            vals.append(math.inf if math.isnan(v) else (-v if s.higher_is_better else v))
        return beaten_by[name], vals, name

    ranks = {n: 1 + sum(beaten_by[o] < beaten_by[n] for o in names) for n in names}
    return [Ranked(n, ranks[n], {s.key: float(candidates[n][s.key]) for s in scores})
            for n in sorted(names, key=raw_order)]


def median_scores(episodes: Iterable[Mapping[str, float]], keys: Iterable[str]) -> dict[str, float]:
    """Per key, the median over episodes (AI-DO ranks on episode medians)."""
    episodes = list(episodes)
    if not episodes:
        raise ValueError("median_scores needs at least one episode")
    return {k: statistics.median(_value(f"episode {i}", e, k) for i, e in enumerate(episodes)) for k in keys}
