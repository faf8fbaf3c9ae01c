"""The decision table: each rule refuses on its own, and a case fails when it is removed."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import pytest

from merging.config import DecisionConfig
from merging.decision import RULES, Rule, accept_message, decide, message
from merging.verify import Alignment
from schemas import REFUSAL_CODES, ReasonCode, RefusalCode

DEFAULTS = DecisionConfig()


def _alignment(evidence: float, anchors: int) -> Alignment:
    ids = np.arange(anchors, dtype=np.int64)
    return Alignment((0.0, 0.0, 0.0), ids, ids, np.ones(anchors), np.zeros(anchors), 0, evidence)


@dataclass
class _Facts:
    """Facts that pass every rule with the defaults; each test spoils one."""

    best: Alignment = field(default_factory=lambda: _alignment(40.0, 8))
    anchors: int = 8
    spread: float = 5.0
    rival_evidence: float = 3.0
    acceptance: float | None = 0.8
    self_similarity: float = 0.1


SPOILED: dict[RefusalCode, _Facts] = {
    RefusalCode.TOO_FEW_ANCHORS: _Facts(anchors=4),
    RefusalCode.WEAK_EVIDENCE: _Facts(best=_alignment(12.0, 8), rival_evidence=0.0),
    RefusalCode.ANCHORS_IN_ONE_CORRIDOR: _Facts(spread=0.8),
    RefusalCode.AMBIGUOUS: _Facts(rival_evidence=30.0),
    RefusalCode.GRIDS_DISAGREE: _Facts(acceptance=0.2),
    RefusalCode.REPETITIVE: _Facts(self_similarity=0.7),
}


def test_the_unspoiled_facts_pass_every_rule() -> None:
    assert decide(_Facts(), DEFAULTS) is None


@pytest.mark.parametrize("code", list(SPOILED))
def test_each_rule_refuses_with_its_code_and_passes_once_removed(code: RefusalCode) -> None:
    facts = SPOILED[code]
    assert decide(facts, DEFAULTS) is code
    without = tuple(rule for rule in RULES if rule.code is not code)
    assert decide(facts, DEFAULTS, without) is None


def test_every_rule_of_the_table_has_a_spoiled_case() -> None:
    assert {rule.code for rule in RULES} == set(SPOILED)


def test_rules_are_checked_in_table_order() -> None:
    # fewer anchors and weak evidence: the anchor rule comes first
    facts = _Facts(anchors=2, best=_alignment(5.0, 2), rival_evidence=0.0)
    assert decide(facts, DEFAULTS) is RefusalCode.TOO_FEW_ANCHORS
    reordered = (RULES[1], RULES[0], *RULES[2:])
    assert decide(facts, DEFAULTS, reordered) is RefusalCode.WEAK_EVIDENCE


def test_the_margin_alone_makes_a_match_ambiguous() -> None:
    # With the default ratio (0.45) and evidence bar (16 nats) the margin never binds:
    # best - second < 4 and second < 0.45 best need best < 7.3. Under a looser ratio a
    # rival 3 nats behind is refused by the margin alone.
    loose = replace(DEFAULTS, ambiguity_ratio=0.95)
    facts = _Facts(rival_evidence=37.0)
    assert decide(facts, loose) is RefusalCode.AMBIGUOUS
    assert decide(facts, replace(loose, min_margin=2.0)) is None


def test_a_pair_without_grids_is_not_refused_by_the_grid_rule() -> None:
    assert decide(_Facts(acceptance=None), DEFAULTS) is None


@pytest.mark.parametrize(
    ("code", "words"),
    [
        (RefusalCode.TOO_FEW_ANCHORS, "only 4 consistent anchor(s); 5 needed"),
        (RefusalCode.WEAK_EVIDENCE, "12.0 nats"),
        (RefusalCode.ANCHORS_IN_ONE_CORRIDOR, "0.8 m across"),
        (RefusalCode.AMBIGUOUS, "30.0 against 40.0"),
        (RefusalCode.GRIDS_DISAGREE, "acceptance 0.20"),
        (RefusalCode.REPETITIVE, "70% as well"),
    ],
)
def test_each_refusal_message_gives_the_figures_that_failed(code: RefusalCode, words: str) -> None:
    assert words in message(code, SPOILED[code], DEFAULTS)


def test_a_code_outside_the_table_has_no_message() -> None:
    with pytest.raises(KeyError):
        message(RefusalCode.NO_LANDMARKS, _Facts(), DEFAULTS)


def test_the_accept_message_names_evidence_and_rival() -> None:
    words = accept_message(_Facts(), "verified again")
    assert "40.0 nats against a rival's 3.0" in words
    assert words.endswith("(verified again)")


def test_every_refusal_code_is_a_reason_code_of_the_same_value() -> None:
    for code in RefusalCode:
        assert ReasonCode.of_refusal(code).value == code.value
    assert set(REFUSAL_CODES) <= {c.value for c in ReasonCode}


def test_rules_are_rules() -> None:
    assert all(isinstance(rule, Rule) for rule in RULES)
    assert len({rule.code for rule in RULES}) == len(RULES)
