"""The merge decision: one ordered table of rules, shared by the full search and re-validation."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from merging.config import DecisionConfig
from merging.verify import Alignment
from schemas import RefusalCode

__all__ = ["RULES", "PairFacts", "Rule", "accept_message", "decide", "message"]


class PairFacts(Protocol):
    """What the rules look at for one pair under its best transform (B into A).

    Implementations compute each fact lazily, so that a rule late in :data:`RULES` (the
    self-similarity test, the costliest) is evaluated only when the earlier ones pass.
    """

    @property
    def best(self) -> Alignment:
        """The best-supported transform and its inliers."""
        ...

    @property
    def anchors(self) -> int:
        """Inliers that count as anchors (``DecisionConfig.anchor_kind_weight``)."""
        ...

    @property
    def spread(self) -> float:
        """Spread of the anchors across their main direction, metres."""
        ...

    @property
    def rival_evidence(self) -> float:
        """Evidence (nats, >= 0) of the strongest distinct rival the grids do not refute."""
        ...

    @property
    def acceptance(self) -> float | None:
        """Wall agreement of the two grids under the best transform; None without grids."""
        ...

    @property
    def self_similarity(self) -> float:
        """How well the anchors fit a shifted copy of their own map, 0..1."""
        ...


Check = Callable[[PairFacts, DecisionConfig], bool]
Describe = Callable[[PairFacts, DecisionConfig], str]


@dataclass(frozen=True)
class Rule:
    """One decision rule: it passes, or the pair is refused with ``code``.

    Attributes
    ----------
    code : RefusalCode
        The refusal when the rule fails.
    passes : callable (facts, config) -> bool
    message : callable (facts, config) -> str
        The refusal in words, with the figures that failed.
    """

    code: RefusalCode
    passes: Check
    message: Describe


def _unambiguous(f: PairFacts, c: DecisionConfig) -> bool:
    second, best = f.rival_evidence, f.best.evidence
    return second < c.ambiguity_ratio * best and best - second >= c.min_margin


RULES: tuple[Rule, ...] = (
    # 1. Enough anchors: in lattice-like buildings a square of four junctions recurs.
    Rule(
        RefusalCode.TOO_FEW_ANCHORS,
        lambda f, c: f.anchors >= c.min_anchors,
        lambda f, c: f"only {f.anchors} consistent anchor(s); {c.min_anchors} needed",
    ),
    # 2. Evidence: a log-likelihood ratio (merging.verify.evidence) above the bar.
    Rule(
        RefusalCode.WEAK_EVIDENCE,
        lambda f, c: f.best.evidence >= c.min_evidence,
        lambda f, c: (
            f"weak evidence: {f.best.evidence:.1f} nats from {f.best.count} anchors; "
            f"{c.min_evidence:.0f} needed"
        ),
    ),
    # 3. Not one corridor: a parallel corridor with the same doors would look alike.
    Rule(
        RefusalCode.ANCHORS_IN_ONE_CORRIDOR,
        lambda f, c: f.spread >= c.min_anchor_spread,
        lambda f, c: (
            f"the anchors lie along one corridor ({f.spread:.1f} m across it); a parallel "
            "corridor could look the same (perceptual aliasing)"
        ),
    ),
    # 4. No rival: neither near the best evidence in ratio nor within the margin.
    Rule(
        RefusalCode.AMBIGUOUS,
        _unambiguous,
        lambda f, c: (
            f"ambiguous: a second transform has evidence {f.rival_evidence:.1f} against "
            f"{f.best.evidence:.1f} nats (perceptual aliasing)"
        ),
    ),
    # 5. The grids, when both robots sent one, do not contradict the landmarks.
    Rule(
        RefusalCode.GRIDS_DISAGREE,
        lambda f, c: f.acceptance is None or f.acceptance >= c.min_acceptance,
        lambda f, c: (
            f"the grids disagree under the landmark match (acceptance {f.acceptance or 0.0:.2f})"
        ),
    ),
    # 6. Not repetitive: the anchors do not fit a shifted copy of their own map.
    Rule(
        RefusalCode.REPETITIVE,
        lambda f, c: f.self_similarity < c.self_similarity_ratio,
        lambda f, c: (
            "repetitive structure: the anchors fit a shifted copy of their own map "
            f"{f.self_similarity:.0%} as well (perceptual aliasing)"
        ),
    ),
)
"""The decision rules in the order they are checked (docs/merging.md §4).

A match is accepted when every rule passes. Each rule was added because a run broke
without it; ``tests/merging/test_decision.py`` has a case per rule that fails when the
rule is removed.
"""


def decide(
    facts: PairFacts, config: DecisionConfig, rules: tuple[Rule, ...] = RULES
) -> RefusalCode | None:
    """The code of the first rule that fails, or None when the match is accepted.

    Parameters
    ----------
    facts : PairFacts
    config : DecisionConfig
    rules : tuple of Rule
        :data:`RULES` unless a caller (a test) drops or reorders one.

    Returns
    -------
    RefusalCode or None
    """
    for rule in rules:
        if not rule.passes(facts, config):
            return rule.code
    return None


def message(code: RefusalCode, facts: PairFacts, config: DecisionConfig) -> str:
    """The words for a refusal by one of :data:`RULES`, with the figures that failed."""
    for rule in RULES:
        if rule.code is code:
            return rule.message(facts, config)
    raise KeyError(code)


def accept_message(facts: PairFacts, note: str = "") -> str:
    """The words for an accepted match."""
    words = (
        f"{facts.best.count} consistent anchors, {facts.best.evidence:.1f} nats against a "
        f"rival's {facts.rival_evidence:.1f}"
    )
    return f"{words} ({note})" if note else words
