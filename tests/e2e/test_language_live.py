"""The session pages in French (the therapist's account reads French): the session form,
the live view of a running session (fast clock), paused, after STOP (the e-stop's
latched bar and the re-arm dialog), and the patient screen opened from the live view,
which speaks the language of the dashboard that opened it. No English word on any of
them (``english_in``; the server's own data, patient codes and exercise names, aside)
and the exact French of a few headings and buttons. Waits are Playwright timeouts
(bounded)."""

from __future__ import annotations

import re

import pytest

from .conftest import START_S, Api, Tab, english_in, expect, new_code, open_live

pytestmark = pytest.mark.e2e


def _data(api: Api) -> tuple[str, ...]:
    """What the server stores and the pages show as it is: patient codes, exercise names."""
    patients = api.ok("GET", "/patients", params={"limit": 500})["items"]
    exercises = api.ok("GET", "/exercises", params={"limit": 500})["items"]
    # the longest first: a name that holds another is taken out whole
    return tuple(
        sorted(
            {p["code"] for p in patients} | {x["name"] for x in exercises}, key=len, reverse=True
        )
    )


def _state(tab: Tab, value: str, text: str, timeout_s: float = 30.0) -> None:
    badge = tab.page.locator("#session-state")
    expect(badge).to_have_attribute("data-state", value, timeout=timeout_s * 1000)
    expect(badge).to_have_text(text)


def test_the_session_form_in_french(french: Tab, api: Api) -> None:
    page = french.page
    api.patient(new_code("PX"))
    french.goto("#/sessions/new")
    expect(page.get_by_role("heading", name="Nouvelle séance", exact=True)).to_be_visible()
    expect(page.get_by_role("button", name="Créer la séance", exact=True)).to_be_visible()
    expect(page.get_by_role("button", name="Ajouter un exercice", exact=True)).to_be_visible()
    expect(page.get_by_label("Répétitions", exact=True)).to_have_value("1")
    expect(page.get_by_role("group", name="Plan (joué dans l'ordre)")).to_be_visible()
    expect(page.locator("p.hint[role=status]")).to_contain_text("s d'exercice en tout (1 élément)")
    assert page.title() == "Nouvelle séance · exorehab"
    assert english_in(page, data=_data(api)) == []

    # a second row: numbered labels, plural total; the form's own checks in French
    page.get_by_role("button", name="Ajouter un exercice", exact=True).click()
    expect(page.get_by_label("Exercice 2", exact=True)).to_be_visible()
    expect(page.get_by_role("button", name="Retirer l'exercice 2", exact=True)).to_be_enabled()
    expect(page.locator("p.hint[role=status]")).to_contain_text("(2 éléments)")
    page.locator("select[name=patient_id]").select_option("")
    page.get_by_label("Vitesse 2", exact=True).fill("9")
    page.get_by_role("button", name="Créer la séance", exact=True).click()
    form = page.locator("form.session-form")
    expect(form.get_by_role("alert").first).to_have_text("Veuillez corriger les 2 champs signalés.")
    expect(form).to_contain_text("Choisissez un patient.")
    expect(form).to_contain_text("Entrez une vitesse supérieure à 0 et d'au plus 4.")
    assert english_in(page, data=_data(api)) == []


def test_the_live_view_stop_rearm_and_patient_screen_in_french(french: Tab, api: Api) -> None:
    page = french.page
    code = new_code("PX")
    sid = api.session(api.patient(code)["id"])
    open_live(french, sid)
    _state(french, "idle", "prévue")
    expect(page.get_by_role("heading", name=f"Séance {sid}", exact=True)).to_be_visible()
    expect(page.get_by_role("heading", name="Erreur de suivi (degrés)", exact=True)).to_be_visible()
    expect(page.get_by_role("heading", name="Vue 3D", exact=True)).to_be_visible()
    expect(page.get_by_role("heading", name="Événements", exact=True)).to_be_visible()
    expect(page.locator("#fault")).to_have_attribute("data-empty", "Aucun défaut")
    expect(page.locator(".facts").first).to_contain_text(f"Patient {code} · ")
    expect(page.locator(".facts").first).to_contain_text("horloge rapide · bras simulé")
    assert english_in(page, data=_data(api)) == []

    page.get_by_role("button", name="Démarrer", exact=True).click()
    _state(french, "running", "en cours", timeout_s=START_S)
    expect(page.locator(".link-state")).to_have_text("Données en direct : connecté")
    expect(page.locator(".progress-text")).to_contain_text(re.compile(r"^Exercice 1 sur 1 \("))
    expect(page.locator("#session-events")).to_contain_text("Démarrée par")
    expect(page.get_by_role("button", name="Arrêter", exact=True)).to_be_enabled()
    expect(page.locator("#estop-help")).to_have_text(
        "Arrêt d'urgence : couple coupé immédiatement (Échap)"
    )
    assert english_in(page, data=_data(api)) == []

    # the patient screen, from the live view: in the live view's language
    with french.context.expect_page() as opened:
        page.get_by_role("button", name="Écran du patient", exact=True).click()
    patient = opened.value
    expect(page.locator(".patient-screen-note")).to_contain_text("Ouvert dans une nouvelle fenêtre")
    expect(patient.locator("html")).to_have_attribute("lang", "fr")
    expect(patient.locator("#ps-words")).to_have_text("Très bien — continuez")
    expect(patient.locator("#ps-task")).to_have_text("Suivez le cercle avec votre coude")
    expect(patient.locator("#ps-count")).to_have_text(re.compile(r"^\d+ sur 100$"))
    expect(patient.locator(".ps-count-label")).to_have_text("Répétition")
    expect(patient.locator("#ps-picture")).to_have_attribute(
        "aria-label", "Le cercle à suivre et votre main"
    )
    assert patient.title() == "Votre séance"
    assert patient.url.endswith(f"#session={sid}&lang=fr"), patient.url
    assert english_in(patient) == []
    patient.reload()  # the language stays with the screen
    expect(patient.locator("#ps-task")).to_have_text("Suivez le cercle avec votre coude")

    page.get_by_role("button", name="Pause", exact=True).click()
    _state(french, "paused", "en pause")
    expect(patient.locator("#ps-words")).to_have_text("Reposez-vous")
    expect(page.get_by_role("button", name="Reprendre", exact=True)).to_be_enabled()
    assert english_in(page, data=_data(api)) == []
    assert english_in(patient) == []

    page.locator("#estop").click()
    _state(french, "stopped", "arrêtée")
    latched = page.locator("#estop-latched")
    expect(latched).to_have_text(
        "Arrêt d'urgence verrouillé : le couple est coupé. Réarmez avant de redémarrer."
    )
    expect(page.locator("#estop-help")).to_have_text("Arrêtée : couple coupé.")
    expect(page.locator("#session-events")).to_contain_text("Arrêt d'urgence enclenché par")
    expect(page.locator(".done-note")).to_have_text(
        "Arrêtée : réarmez pour la relancer, ou voir son dossier et son rapport."
    )
    expect(patient.locator("#ps-words")).to_have_text("Le thérapeute a arrêté la séance")
    # the control runtime's own reason, in French (app.reasons: the stream tells it in
    # English at once, the REST status words it within the second)
    estopped = "arrêt d'urgence actionné : couple coupé, verrouillé jusqu'au réarmement"
    expect(page.locator("#fault")).to_have_text(estopped)
    for _ in range(20):  # and it stays so: the stream's English never replaces it
        assert page.locator("#fault").inner_text() == estopped
        page.wait_for_timeout(100)
    assert english_in(page, data=_data(api)) == []

    page.get_by_role("button", name="Réarmer", exact=True).click()
    dialog = page.get_by_role("dialog")
    expect(dialog.get_by_role("heading")).to_have_text(f"Réarmer la séance {sid} ?")
    expect(dialog).to_contain_text("Rien ne bouge avant que vous appuyiez sur Démarrer.")
    expect(dialog.get_by_role("button", name="Confirmer", exact=True)).to_be_visible()
    assert english_in(page, data=_data(api)) == []
    dialog.get_by_role("button", name="Annuler", exact=True).click()
    expect(dialog).to_be_hidden()
    _state(french, "stopped", "arrêtée")
    patient.close()
