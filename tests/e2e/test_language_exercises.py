"""The exercise pages, the users page and the login page in French: the library, an
exercise (its plot, the check against a patient and the fitted copy), the editor (with
a value that is not a number), teach and replay (the fast clock), the users page for
an admin who reads French, and the login page after choosing French there. No English
word shows (``english_in``, less the data people typed: custom exercises' names and
descriptions, patient codes, usernames; the built-ins and the server's messages are
French), and a few
exact French strings per page. Also: the admin chooses an account's language on the
users page, and the API shows it. Waits are Playwright timeouts (bounded)."""

from __future__ import annotations

import re
from collections.abc import Iterator

import pytest

from .conftest import (
    PASSWORD,
    USERNAME,
    Api,
    Server,
    Tab,
    english_in,
    expect,
    login,
    new_code,
    patient_body,
)
from .test_users import ADMIN, ADMIN_PASSWORD, _as_admin, _user, admin  # noqa: F401

pytestmark = pytest.mark.e2e


def _library_words(api: Api) -> tuple[str, ...]:
    """The custom exercises' names and descriptions (data as their authors typed it;
    the built-ins' are in the reader's language)."""
    items = [x for x in api.ok("GET", "/exercises?limit=500")["items"] if x["kind"] == "custom"]
    return tuple(
        sorted(
            {w for x in items for w in (x["name"], x["description"]) if w}, key=len, reverse=True
        )
    )


def _codes(api: Api) -> tuple[str, ...]:
    return tuple(p["code"] for p in api.ok("GET", "/patients?limit=500")["items"])


def _narrow_patient(api: Api) -> dict:
    """A patient whose elbow reaches 80° only: the library's elbow flexion (10° to
    100°) does not fit them."""
    joints = api.ok("GET", "/exercises/limits")["joints"]
    lower = [j["lower_deg"] for j in joints]
    upper = [j["upper_deg"] for j in joints]
    upper[3] = 80.0
    body = {**patient_body(new_code("FR")), "rom_lower_deg": lower, "rom_upper_deg": upper}
    return dict(api.ok("POST", "/patients", json=body))


def test_the_library_an_exercise_and_the_editor_in_french(french: Tab, api: Api) -> None:
    page = french.page
    patient = _narrow_patient(api)

    # the library
    french.goto("#/exercises")
    expect(page.get_by_role("heading", name="Exercices", exact=True)).to_be_visible()
    expect(page.get_by_role("link", name="Nouvel exercice", exact=True)).to_be_visible()
    expect(page.get_by_role("link", name="Enregistrer un mouvement", exact=True)).to_be_visible()
    table = page.locator("table.exercises")
    expect(table.get_by_role("columnheader", name="Couple maximal (N·m)")).to_be_visible()
    expect(table.get_by_role("cell", name="Bibliothèque").first).to_be_visible()
    assert english_in(page, data=_library_words(api) + _codes(api)) == []

    # an exercise: its plot, its figures, the check against a patient, a fitted copy
    french.goto("#/exercises/elbow-flexion")
    expect(page.get_by_role("heading", name="Consigne θd(t) par articulation")).to_be_visible()
    expect(page.locator("#preview-plot canvas")).to_have_count(1)
    expect(page.locator("#preview-plot")).to_contain_text("θd (degrés) en fonction du temps")
    expect(page.locator("p.facts")).to_have_text(
        re.compile(
            r"^Exercice de la bibliothèque · une répétition dure \d+,\d s"
            r" à la vitesse 1 · répétable$"
        )
    )
    expect(page.get_by_role("link", name="Retour à la bibliothèque")).to_be_visible()
    page.get_by_label("Patient", exact=True).select_option(str(patient["id"]))
    page.get_by_role("button", name="Vérifier pour ce patient", exact=True).click()
    result = page.locator(".check-result")
    expect(result).to_contain_text(re.compile(r"Ne convient pas à ce patient \(\d+ problèmes?\) :"))
    # the server's own messages (its words, not the page's)
    check = api.ok(
        "POST",
        f"/exercises/elbow-flexion/validate?patient_id={patient['id']}&speed=1&repetitions=1",
    )
    assert check["violations"]  # the server's messages are in French too
    assert english_in(page, data=_library_words(api) + _codes(api)) == []
    page.get_by_role("button", name="Faire une copie adaptée à ce patient", exact=True).click()
    fitted = page.locator("#fit-result")
    expect(fitted).to_contain_text("Il convient à ce patient.")
    expect(fitted).to_contain_text(re.compile(r"Coude : de 10° à 100° devient de \d+° à \d+°"))
    expect(fitted.get_by_role("link", name="L'ouvrir", exact=True)).to_be_visible()
    assert english_in(page, data=_library_words(api) + _codes(api)) == []
    french.screenshot("exercise-fr-1280x800")

    # the editor, and a value that is not a number
    french.goto("#/exercises/new")
    expect(page.get_by_role("heading", name="Éditeur d'exercices", exact=True)).to_be_visible()
    expect(page.locator("#editor-plot canvas")).to_have_count(1)
    expect(page.locator("#editor-plot")).to_contain_text("points de passage")
    expect(page.locator("#editor-plot")).to_have_attribute("data-peak", "90.0")  # not "90,0"
    cell = page.locator("#editor-waypoints tbody tr").nth(1).get_by_label("Coude (°)", exact=True)
    cell.fill("beaucoup")
    page.get_by_role("button", name="Enregistrer comme exercice personnalisé", exact=True).click()
    expect(page.locator("#editor-alert")).to_have_text(
        "Non enregistré : une valeur n'est pas un nombre."
    )
    expect(cell.locator("xpath=..").locator(".field-error")).to_have_text(
        "Un nombre, s'il vous plaît."
    )
    expect(cell).to_have_attribute("aria-invalid", "true")
    assert english_in(page, data=_codes(api)) == []
    french.screenshot("editor-fr-1280x800")
    assert not french.page_errors and not french.outside_urls()


def test_teach_and_replay_in_french(french: Tab, api: Api) -> None:
    page = french.page
    patient = api.patient(new_code("FR"))
    french.goto("#/exercises")
    page.get_by_role("link", name="Enregistrer un mouvement", exact=True).click()
    title = "Enregistrer un mouvement (apprentissage et reproduction)"
    expect(page.get_by_role("heading", name=title)).to_be_visible()
    page.locator("#teach-patient").select_option(str(patient["id"]))
    expect(page.locator("#teach-clock option[value=fast]")).to_have_text(
        "Rapide (simulation seulement)"
    )
    page.locator("#teach-clock").select_option("fast")
    expect(page.locator("#teach-demo")).to_have_value("elbow-flexion")
    assert english_in(page, data=_library_words(api) + _codes(api)) == []
    page.get_by_role("button", name="Démarrer l'enregistrement", exact=True).click()
    trim = page.locator("#teach-trim")
    expect(trim).to_be_visible(timeout=180_000)
    expect(page.locator("#teach-status")).to_have_text("Terminée")
    expect(trim.get_by_role("heading", name="Rogner, lisser et enregistrer")).to_be_visible()
    expect(trim.locator("#teach-plot")).to_contain_text(
        "Angles articulaires enregistrés (degrés) en fonction du temps"
    )
    # the trim's values are for the input (and the server): "1.50", never "1,50"
    start = page.locator("#trim-start").input_value()
    assert re.fullmatch(r"\d+\.\d\d", start), start
    expect(page.locator("#trim-name")).to_have_value(f"Mouvement enregistré ({patient['code']})")
    name = "Coude guidé"
    page.locator("#trim-name").fill(name)
    page.get_by_role("button", name="Enregistrer comme exercice personnalisé", exact=True).click()
    saved = page.locator("#teach-saved")
    expect(saved).to_contain_text(f"« {name} » enregistré : ", timeout=60_000)  # fitted first
    expect(saved).to_contain_text("Il convient à ce patient.")
    expect(saved.get_by_role("link", name="Ouvrir l'exercice", exact=True)).to_be_visible()
    assert english_in(page, data=_library_words(api) + _codes(api)) == []  # STOP's help too
    french.screenshot("teach-fr-1280x800")
    assert not french.page_errors and not french.outside_urls()


@pytest.fixture
def admin_in_french(server: Server, admin: str) -> Iterator[None]:  # noqa: F811
    """The admin's account reads French, as the ``french`` fixture does for the
    therapist; back to the clinic's language afterwards."""
    with _as_admin(server) as client:
        assert client.patch("/users/me", json={"language": "fr"}).is_success
    try:
        yield
    finally:
        with _as_admin(server) as client:
            assert client.patch("/users/me", json={"language": None}).is_success


def test_the_users_page_in_french_sets_an_accounts_language(
    ui: Tab, server: Server, admin_in_french: None
) -> None:
    page = ui.page
    login(ui, ADMIN, ADMIN_PASSWORD)
    expect(page.locator("html")).to_have_attribute("lang", "fr")
    ui.goto("#/users")
    expect(page.get_by_role("heading", name="Utilisateurs", exact=True)).to_be_visible()
    table = page.locator("table.users")
    expect(table.get_by_role("columnheader", name="Langue", exact=True)).to_be_visible()
    expect(table.locator(f'tr[data-user="{ADMIN}"] th')).to_contain_text("(vous)")
    mine = table.get_by_label(f"Langue de {ADMIN}", exact=True)
    expect(mine).to_have_value("fr")
    expect(page.get_by_role("button", name="Créer l'utilisateur", exact=True)).to_be_visible()

    # a new account that reads French, chosen when creating it
    name = new_code("compte").lower()
    page.get_by_label("Nom d'utilisateur", exact=True).fill(name)
    page.get_by_label("Mot de passe", exact=True).fill("un mot de passe assez long")
    form = page.locator("form.user-form")
    expect(form.get_by_label("Langue", exact=True).locator("option").first).to_have_text(
        "Par défaut (English)"
    )
    form.get_by_label("Langue", exact=True).select_option("fr")
    page.get_by_role("button", name="Créer l'utilisateur", exact=True).click()
    expect(page.locator(".saved")).to_have_text(f"Utilisateur {name} créé.")
    with _as_admin(server) as client:
        assert _user(client, name)["language"] == "fr"
        usernames = tuple(
            u["username"] for u in client.get("/users", params={"limit": 500}).json()["items"]
        )
    assert english_in(page, data=usernames) == []
    ui.screenshot("users-fr-1280x800")

    # changed in its row: English, then the clinic's default (null)
    row = table.locator(f'tr[data-user="{name}"]')
    expect(row.get_by_label(f"Langue de {name}", exact=True)).to_have_value("fr")
    row.get_by_label(f"Langue de {name}", exact=True).select_option("en")
    expect(page.locator(".saved")).to_have_text(
        f"{name} lit maintenant le tableau de bord en English."
    )
    with _as_admin(server) as client:
        assert _user(client, name)["language"] == "en"
    row = table.locator(f'tr[data-user="{name}"]')
    row.get_by_label(f"Langue de {name}", exact=True).select_option("")
    expect(page.locator(".saved")).to_have_text(
        f"{name} lit maintenant le tableau de bord dans la langue de la clinique (English)."
    )
    with _as_admin(server) as client:
        assert _user(client, name)["language"] is None
    assert not ui.page_errors and not ui.outside_urls()


def test_the_login_page_in_french_after_choosing_it(ui: Tab) -> None:
    page = ui.page
    ui.goto("#/login")
    expect(page.get_by_role("heading", name="Sign in to exorehab")).to_be_visible()
    page.locator("#login-language").select_option("fr")
    expect(page.locator("html")).to_have_attribute("lang", "fr")
    expect(page.get_by_role("heading", name="Se connecter à exorehab", exact=True)).to_be_visible()
    expect(page.get_by_role("button", name="Se connecter", exact=True)).to_be_visible()
    assert english_in(page) == []
    # the browser keeps the choice: French again after a reload, before anyone signs in
    page.reload()
    expect(page.get_by_role("heading", name="Se connecter à exorehab", exact=True)).to_be_visible()
    expect(page.locator("#login-language")).to_have_value("fr")
    page.get_by_role("button", name="Se connecter", exact=True).click()
    expect(page.get_by_role("alert")).to_have_text(
        "Entrez votre nom d'utilisateur et votre mot de passe."
    )
    assert english_in(page) == []
    ui.screenshot("login-fr-1280x800")
    # a wrong password, then the right one, through the French labels
    page.get_by_label("Nom d'utilisateur", exact=True).fill(USERNAME)
    page.get_by_label("Mot de passe", exact=True).fill("pas le bon mot de passe")
    page.get_by_role("button", name="Se connecter", exact=True).click()
    expect(page.get_by_role("alert")).to_have_text("Nom d'utilisateur ou mot de passe incorrect.")
    page.get_by_label("Mot de passe", exact=True).fill(PASSWORD)
    page.get_by_role("button", name="Se connecter", exact=True).click()
    expect(page.locator("#sign-out")).to_be_visible()
    assert not ui.page_errors and not ui.outside_urls()
