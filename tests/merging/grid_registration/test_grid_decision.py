"""The grid path's rules, each on its own (merging.grid_registration.grid_decision)."""

from __future__ import annotations

import pytest

from merging.grid_registration import GridRefusal, GridRegistrationConfig, grid_decision

CONFIG = GridRegistrationConfig()
# a clear merge: many patches, few walls in free space, strong and unique
CLEAR = {"patches": 60.0, "free_share": 0.02, "evidence": 50.0, "rival_evidence": 0.0}


def _decide(**change: float) -> GridRefusal | None:
    facts = {**CLEAR, **change}
    return grid_decision(
        facts["patches"], facts["free_share"], facts["evidence"], facts["rival_evidence"], CONFIG
    )[0]


def test_a_clear_match_is_accepted_with_its_reason() -> None:
    refusal, reason = grid_decision(60.0, 0.02, 50.0, 0.0, CONFIG)
    assert refusal is None
    assert reason == "grids agree"


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        ({"patches": CONFIG.min_patches - 1.0}, GridRefusal.NO_OVERLAP),
        ({"free_share": CONFIG.max_free_share + 0.01}, GridRefusal.CONTRADICTED),
        ({"evidence": CONFIG.min_evidence - 0.1, "rival_evidence": -50.0}, GridRefusal.WEAK),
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
    assert _decide(free_share=contested, rival_evidence=unique) is None
    assert _decide(free_share=contested, rival_evidence=close) is GridRefusal.CONTRADICTED
    # the same rival is fine when the walls are clean
    assert _decide(free_share=CONFIG.clean_free_share, rival_evidence=close) is None


def test_the_contradiction_reason_names_the_share_and_the_margin() -> None:
    refusal, reason = grid_decision(60.0, 0.12, 50.0, 40.0, CONFIG)
    assert refusal is GridRefusal.CONTRADICTED
    assert "12%" in reason
    assert "10.0 nats" in reason


def test_the_veto_sits_above_the_clean_share() -> None:
    assert CONFIG.clean_free_share < CONFIG.max_free_share
    assert CONFIG.contested_margin > CONFIG.min_margin
