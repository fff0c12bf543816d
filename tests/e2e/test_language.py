"""The dashboard in French, chosen per user: the account's language applies at sign-in,
the frame's picker changes it (kept for the account), and the frame speaks it."""

from __future__ import annotations

from typing import Any

from .conftest import PASSWORD, USERNAME, Api, Tab, english_in, expect, login


def test_the_frame_speaks_the_users_language(french: Tab) -> None:
    page = french.page
    expect(page.locator("#sign-out")).to_have_text("Se déconnecter")
    nav = page.get_by_role("navigation")
    expect(nav.get_by_role("link", name="Nouvelle séance")).to_be_visible()
    expect(nav.get_by_role("link", name="Historique")).to_be_visible()
    expect(page.locator("#who")).to_contain_text("(thérapeute)")
    french.goto("#/nowhere")
    expect(page.get_by_role("heading", name="Page introuvable")).to_be_visible()
    assert english_in(page) == []


def _choose(page: Any, code: str) -> None:
    """Choose ``code`` in the frame's picker and wait for the account's PATCH to be
    answered: the page shows the new language first (app.js), then tells the server."""
    with page.expect_response(
        lambda r: r.url.endswith("/api/v1/users/me") and r.request.method == "PATCH"
    ) as answer:
        page.locator("#language").select_option(code)
    assert answer.value.status == 200, answer.value.text()


def test_the_picker_changes_the_language_and_the_account_keeps_it(ui: Tab, api: Api) -> None:
    page = ui.page
    try:
        login(ui)
        expect(page.locator("html")).to_have_attribute("lang", "en")
        _choose(page, "fr")
        expect(page.locator("#sign-out")).to_have_text("Se déconnecter")
        expect(page.locator("html")).to_have_attribute("lang", "fr")
        # kept for the account, not just this page
        assert api.ok("GET", "/users/me")["language"] == "fr"
        _choose(page, "en")
        expect(page.locator("#sign-out")).to_have_text("Sign out")
        assert api.ok("GET", "/users/me")["language"] == "en"
    finally:
        api.ok("PATCH", "/users/me", json={"language": None})


def test_an_account_without_a_choice_reads_the_clinics_language(ui: Tab, api: Api) -> None:
    """The browser last showed French (the login page's choice), but the account has
    not chosen: once signed in, the clinic's default (English here) applies."""
    page = ui.page
    assert api.ok("GET", "/users/me")["language"] is None
    assert api.ok("GET", "/clinic")["language"] == "en"
    ui.goto("#/login")
    page.evaluate("() => localStorage.setItem('exorehab.language', 'fr')")
    page.reload()
    expect(page.locator("html")).to_have_attribute("lang", "fr")  # before sign-in
    page.get_by_label("Nom d'utilisateur", exact=True).fill(USERNAME)
    page.get_by_label("Mot de passe", exact=True).fill(PASSWORD)
    page.get_by_role("button", name="Se connecter", exact=True).click()
    expect(page.locator("#sign-out")).to_be_visible()
    expect(page.locator("html")).to_have_attribute("lang", "en")
    expect(page.locator("#sign-out")).to_have_text("Sign out")
