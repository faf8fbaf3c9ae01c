"""The grid path's rules, each on its own (merging.grid_registration.grid_decision)."""

from __future__ import annotations

import pytest

from merging.grid_registration import GridRefusal, GridRegistrationConfig, grid_decision

CONFIG = GridRegistrationConfig()
# a clear merge: many patches, few walls in free space, strong and unique
CLEAR = {
    "patches": 60.0,
    "free_share": 0.02,
    "evidence": 50.0,
    "rival_evidence": 0.0,
    "significance": 20.0,
}


def _decide(**change: float) -> GridRefusal | None:
    facts = {**CLEAR, **change}
    return grid_decision(
        facts["patches"],
        facts["free_share"],
        facts["evidence"],
        facts["rival_evidence"],
        CONFIG,
        significance=facts["significance"],
        uniqueness=facts.get("uniqueness", float("-inf")),
    )[0]


def test_a_clear_match_is_accepted_with_its_reason() -> None:
    refusal, reason = grid_decision(60.0, 0.02, 50.0, 0.0, CONFIG, significance=20.0)
    assert refusal is None
    assert reason == "grids agree"


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        ({"patches": CONFIG.min_patches - 1.0}, GridRefusal.NO_OVERLAP),
        ({"free_share": CONFIG.max_free_share + 0.01}, GridRefusal.CONTRADICTED),
        (
            {"evidence": CONFIG.min_evidence - 0.1, "rival_evidence": -50.0, "significance": 0.0},
            GridRefusal.WEAK,
        ),
        ({"rival_evidence": 50.0 - CONFIG.min_margin + 0.1}, GridRefusal.AMBIGUOUS),
    ],
)
def test_each_rule_refuses_on_its_own(change: dict[str, float], expected: GridRefusal) -> None:
    assert _decide(**change) is expected


def test_walls_in_free_space_need_a_unique_transform() -> None:
    """Between the clean share and the veto, the match needs the contested margin."""
    contested = (CONFIG.clean_free_share + CONFIG.max_free_share) / 2.0
    unique = 50.0 - CONFIG.contested_margin - 0.1
    close = 50.0 - CONFIG.contested_margin + 0.1
    plain = CONFIG.min_significance - 0.1  # does not stand out of its chance peaks
    assert _decide(free_share=contested, rival_evidence=unique, significance=plain) is None
    assert (
        _decide(free_share=contested, rival_evidence=close, significance=plain)
        is GridRefusal.CONTRADICTED
    )
    # the same rival is fine when the walls are clean
    assert (
        _decide(free_share=CONFIG.clean_free_share, rival_evidence=close, significance=plain)
        is None
    )


def test_a_contested_transform_and_lead_standing_out_of_the_chance_peaks_need_no_lead() -> None:
    """Both the transform and its lead over the rival must be significant; the other
    rules still hold."""
    contested = (CONFIG.clean_free_share + CONFIG.max_free_share) / 2.0
    close = 50.0 - CONFIG.contested_margin + 0.1
    significant = CONFIG.min_significance + 0.1
    plain = CONFIG.min_significance - 0.1
    both = {"free_share": contested, "significance": significant, "uniqueness": significant}
    assert _decide(rival_evidence=close, **both) is None
    # either statistic alone is not enough (a mirrored wing: the best stands out of the
    # chance peaks, but so does its rival)
    assert (
        _decide(rival_evidence=close, **{**both, "uniqueness": plain}) is GridRefusal.CONTRADICTED
    )
    assert (
        _decide(rival_evidence=close, **{**both, "significance": plain}) is GridRefusal.CONTRADICTED
    )
    # not the veto, not the evidence floor, not the ambiguity margin
    assert (
        _decide(**{**both, "free_share": CONFIG.max_free_share + 0.01}) is GridRefusal.CONTRADICTED
    )
    assert (
        _decide(evidence=CONFIG.min_evidence_significant - 0.1, rival_evidence=-50.0, **both)
        is GridRefusal.WEAK
    )
    assert _decide(rival_evidence=50.0 - CONFIG.min_margin + 0.1, **both) is GridRefusal.AMBIGUOUS


def test_the_contradiction_reason_names_the_share_and_the_margin() -> None:
    refusal, reason = grid_decision(60.0, 0.12, 50.0, 40.0, CONFIG, significance=2.0)
    assert refusal is GridRefusal.CONTRADICTED
    assert "12%" in reason
    assert "10.0 nats" in reason
    assert "or a transform and a lead each 6 above the chance peaks: 2.0 and " in reason
    assert reason.endswith("no tail of chance peaks)")  # no uniqueness given


def test_the_veto_sits_above_the_clean_share() -> None:
    assert CONFIG.clean_free_share < CONFIG.max_free_share
    assert CONFIG.contested_margin > CONFIG.min_margin


def test_a_transform_standing_out_of_its_chance_peaks_needs_less_evidence() -> None:
    """Below the bar, the evidence of a significant transform still suffices."""
    between = (CONFIG.min_evidence_significant + CONFIG.min_evidence) / 2.0
    significant = CONFIG.min_significance + 0.1
    assert _decide(evidence=between, rival_evidence=-50.0, significance=significant) is None
    assert (
        _decide(evidence=between, rival_evidence=-50.0, significance=significant - 0.2)
        is GridRefusal.WEAK
    )
    assert (
        _decide(
            evidence=CONFIG.min_evidence_significant - 0.1,
            rival_evidence=-50.0,
            significance=50.0,
        )
        is GridRefusal.WEAK
    )
    # above the bar, no significance is asked for (a pair without a tail: -inf)
    assert _decide(significance=float("-inf")) is None
    assert CONFIG.min_evidence_significant < CONFIG.min_evidence


def test_the_weak_reason_names_both_figures_and_both_bars() -> None:
    refusal, reason = grid_decision(60.0, 0.02, 15.0, -50.0, CONFIG, significance=1.25)
    assert refusal is GridRefusal.WEAK
    assert "15.0 nats against chance" in reason
    assert "1.2 above this pair's chance peaks" in reason
    bars = (
        f"{CONFIG.min_evidence:.0f} needed, or {CONFIG.min_evidence_significant:.0f} with "
        f"{CONFIG.min_significance:.0f} above the chance peaks"
    )
    assert bars in reason


def test_a_pair_without_a_tail_of_chance_peaks_says_so_in_words() -> None:
    _, reason = grid_decision(60.0, 0.02, 15.0, -50.0, CONFIG, significance=float("-inf"))
    assert "inf" not in reason
    assert "too few distinct chance peaks" in reason
