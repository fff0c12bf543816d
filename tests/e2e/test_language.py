"""The dashboard in French, chosen per user: the account's language applies at sign-in,
the frame's picker changes it (kept for the account), and the frame speaks it."""

from __future__ import annotations

from .conftest import Api, Tab, english_in, expect, login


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


def test_the_picker_changes_the_language_and_the_account_keeps_it(ui: Tab, api: Api) -> None:
    page = ui.page
    try:
        login(ui)
        expect(page.locator("html")).to_have_attribute("lang", "en")
        page.locator("#language").select_option("fr")
        expect(page.locator("#sign-out")).to_have_text("Se déconnecter")
        expect(page.locator("html")).to_have_attribute("lang", "fr")
        # kept for the account, not just this page
        assert api.ok("GET", "/users/me")["language"] == "fr"
        page.locator("#language").select_option("en")
        expect(page.locator("#sign-out")).to_have_text("Sign out")
        assert api.ok("GET", "/users/me")["language"] == "en"
    finally:
        api.ok("PATCH", "/users/me", json={"language": None})
