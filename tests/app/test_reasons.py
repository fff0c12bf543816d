"""A protective stop's reason as a template and values (app/reasons.py), written in the
reader's language by the web side (app.server.validation.fault_words)."""

from __future__ import annotations

import json

import pytest

from app.reasons import Reason, english_number
from app.server import i18n
from app.server.validation import fault_words

ROM = "{joint}: {deg}° is outside its range of motion of {lo}° to {hi}°"


def _rom(deg: float = 23.9) -> Reason:
    return Reason(ROM, {"joint": 4, "deg": deg, "lo": 27, "hi": 120})


@pytest.mark.parametrize(
    ("value", "text"), [(95.5, "95.5"), (95.0, "95"), (95.04, "95"), (-0.01, "0"), (-2.25, "-2.2")]
)
def test_an_english_number_has_one_decimal_at_most(value: float, text: str) -> None:
    assert english_number(value) == text


def test_a_reason_in_english_names_the_joint_in_words() -> None:
    assert _rom().english() == "Elbow: 23.9° is outside its range of motion of 27° to 120°"
    assert Reason("{joint} is J9", {"joint": 9}).english() == "J9 is J9"  # beyond the device


def test_a_reason_survives_json_and_garbage_is_none() -> None:
    again = Reason.from_dict(json.loads(json.dumps(_rom().as_dict())))
    assert again == _rom() and again is not None and again.english() == _rom().english()
    for bad in (None, "text", {"msgid": 3}, {"msgid": ROM, "params": [1]}, {"params": {}}):
        assert Reason.from_dict(bad) is None


@pytest.fixture
def french():
    token = i18n.use("fr")
    try:
        yield
    finally:
        i18n._language.reset(token)


def test_a_fault_in_french_from_its_reason(french) -> None:
    text = _rom().english()
    assert (
        fault_words(text, [_rom().as_dict()])
        == "Coude : 23,9° est hors de son amplitude de 27° à 120°"
    )


def test_only_the_reason_of_that_very_fault_is_used(french) -> None:
    """A reason kept from an earlier fault never rewrites another fault's text."""
    earlier = _rom(10.0).as_dict()
    text = _rom().english()
    assert fault_words(text, [earlier]) == text
    assert fault_words(text, [None, "x", earlier, _rom().as_dict()]).startswith("Coude : 23,9°")
    free = "the dashboard went silent for 2 s"  # a free-text reason: as it is
    assert fault_words(free, [_rom().as_dict()]) == free
    # a reason without values is its own template
    assert fault_words("the controller produced an invalid torque", []) == (
        "le contrôleur a produit un couple invalide"
    )
    assert fault_words("{not a template}", []) == "{not a template}"
    assert fault_words(None, [_rom().as_dict()]) is None


def test_english_readers_get_the_text_as_it_is() -> None:
    text = _rom().english()
    assert fault_words(text, [_rom().as_dict()]) == text
