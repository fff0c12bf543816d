"""The clinical pages in French (issue 13): the patient list, the patient form (new and
edited, with its errors), an assessment with the robot, the progress page, the course
report, the history and a session's record, for a therapist whose account reads
French. No English word of these pages shows (``english_in``), and a few of their
French strings are checked exactly.

What is not these pages' words is left out of the check by name (``data=``): the test's
own patient code, the library's exercise name, the server's messages (a field's error,
the assessment's instruction, a plan's end). Sessions run
to their end on the simulated plant (``fast`` clock), as in ``test_course``.
"""

from __future__ import annotations

import pytest

from .conftest import Api, Tab, english_in, expect, new_code, patient_body, readme_image
from .test_course import _run

pytestmark = pytest.mark.e2e


def test_the_patient_list_and_form_in_french(french: Tab, api: Api) -> None:
    page = french.page
    code = new_code("FRPAT")
    body = {**patient_body(code), "diagnosis": f"Hémiparésie {code}", "affected_side": "left"}
    pid = api.ok("POST", "/patients", json=body)["id"]

    # the list, searched by the diagnosis
    french.goto("#/patients")
    expect(page.get_by_role("heading", name="Patients", exact=True)).to_be_visible()
    expect(page.get_by_role("link", name="Nouveau patient", exact=True)).to_be_visible()
    page.get_by_label("Rechercher des patients", exact=True).fill(code)
    expect(page.get_by_text(f"1 patient correspond à « {code} »", exact=True)).to_be_visible()
    row = page.locator("table.list tbody tr")
    expect(row).to_have_count(1)
    expect(row.locator("td").nth(1)).to_have_text("Gauche")
    expect(row.locator("td").nth(2)).to_have_text("droit")
    expect(row.get_by_role("link", name="Planifier une séance", exact=True)).to_be_visible()
    expect(page.get_by_role("columnheader", name="Dernière séance", exact=True)).to_be_visible()
    assert english_in(page, data=(code,)) == []

    # a new patient: nothing typed, so the form says what is missing
    french.goto("#/patients/new")
    expect(page.get_by_role("heading", name="Nouveau patient", exact=True)).to_be_visible()
    expect(page.get_by_text("Amplitude articulaire (degrés)", exact=True)).to_be_visible()
    page.get_by_role("button", name="Enregistrer le patient", exact=True).click()
    expect(page.locator(".patient-form .alert")).to_have_text(
        "Veuillez corriger les 3 champs signalés."
    )
    code_input = page.get_by_label("Code du patient", exact=True)
    expect(code_input).to_have_attribute("aria-invalid", "true")
    expect(page.locator(f"#{code_input.get_attribute('id')}-err")).to_have_text(
        "Saisissez un code de patient."
    )
    assert english_in(page) == []

    # the patient edited: the elbow's upper limit past the device's, refused by the server
    french.goto(f"#/patients/{pid}")
    expect(page.get_by_role("heading", name=f"Patient {code}", exact=True)).to_be_visible()
    expect(page.locator("#last-session")).to_contain_text("Dernière séance : aucune pour l'instant")
    page.locator("#rom-upper-3").fill("500")
    page.get_by_role("button", name="Enregistrer le patient", exact=True).click()
    error = page.locator("#rom-upper-3-err")
    expect(error).not_to_be_empty()
    expect(page.locator("#rom-upper-3")).to_have_attribute("aria-invalid", "true")
    expect(page.get_by_role("link", name="Évaluer avec le robot", exact=True)).to_be_visible()
    server_words = error.inner_text()  # the server's message, translated elsewhere
    assert english_in(page, data=(code, f"Hémiparésie {code}", server_words)) == []


def test_an_assessment_in_french(french: Tab, api: Api) -> None:
    page = french.page
    code = new_code("FREVAL")
    pid = api.patient(code)["id"]
    french.goto(f"#/patients/{pid}/assess")
    expect(
        page.get_by_role("heading", name=f"Évaluation avec le robot : {code}", exact=True)
    ).to_be_visible()
    expect(page.get_by_label("Coude", exact=True)).to_be_checked()
    expect(page.locator("#assess-how")).to_contain_text("Le robot suit le bras")
    expect(page.locator("#assess-list")).to_have_text("Aucune pour l'instant.")
    page.locator("#assess-clock").select_option("fast")
    page.get_by_role("button", name="Lancer l'évaluation", exact=True).click()
    table = page.locator("#assess-result table")
    expect(table).to_be_visible(timeout=180_000)
    expect(page.locator("#assess-status")).to_have_text("Terminée")
    expect(page.locator("#assess-result h2")).to_have_text(
        "Amplitude articulaire active : résultats"
    )
    expect(table.locator("thead th")).to_have_text(
        [
            "Articulation",
            "Mesurée",
            "Amplitude actuelle",
            "Amplitude de l'appareil",
            "Proposée (à modifier au besoin)",
        ]
    )
    expect(table.get_by_label("Coude, supérieure (°)", exact=True)).to_be_visible()
    expect(page.locator("#assess-plot")).to_contain_text("l'amplitude actuelle du patient")
    expect(page.locator("#assess-list")).to_contain_text("Amplitude articulaire active, Coude")
    expect(
        page.get_by_role("button", name="Accepter cette amplitude articulaire", exact=True)
    ).to_be_visible()
    instruction = page.locator("#assess-instruction").inner_text()  # the server's words
    assert english_in(page, data=(code, instruction)) == []
    page.get_by_role("button", name="Accepter cette amplitude articulaire", exact=True).click()
    expect(page.locator("#assess-accepted")).to_have_text(
        "Acceptée : l'amplitude articulaire du patient est mise à jour."
    )
    expect(page.locator("#assess-list")).to_contain_text("acceptée")
    assert english_in(page, data=(code, instruction)) == []


def test_progress_report_history_and_record_in_french(french: Tab, api: Api) -> None:
    page = french.page
    code = new_code("FRSUIVI")
    pid = api.ok("POST", "/patients", json={**patient_body(code), "affected_side": "both"})["id"]
    first, second = _run(api, pid), _run(api, pid)
    assert first["state"] == second["state"] == "completed", (first, second)
    api.ok("PATCH", f"/sessions/{first['id']}", json={"pain_after": 3})
    api.ok("PATCH", f"/sessions/{second['id']}", json={"pain_before": 3, "pain_after": 1.5})
    data = (code,)  # the library's and the server's words are French too

    # progress: the trends, the sessions, two side by side
    french.goto(f"#/patients/{pid}/progress")
    expect(
        page.get_by_role("heading", name=f"Progression · patient {code}", exact=True)
    ).to_be_visible()
    expect(page.locator("#progress-plots .uplot")).to_have_count(3)
    expect(page.locator("#progress-range")).to_contain_text("Toutes les séances : 2 séances.")
    expect(page.get_by_text("côté atteint : les deux · bras traité : droit")).to_be_visible()
    compare = page.locator("#compare-table table")
    expect(compare.locator("caption")).to_have_text(
        f"Séance {first['id']} à côté de la séance {second['id']}"
    )
    expect(compare.locator("tr", has_text="Coude : amplitude atteinte (°)")).to_have_count(1)
    # French numbers: "-1,5", the pain after from 3 to 1.5
    expect(compare.locator("tr", has_text="Douleur après (EVA)").locator("td.change")).to_have_text(
        "-1,5"
    )
    expect(page.locator("table.course-sessions")).to_contain_text("1,5 / 10")
    expect(page.get_by_role("heading", name="Deux séances côte à côte", exact=True)).to_be_visible()
    assert english_in(page, data=data) == []
    full = french.screenshot("progress-fr-1280x800")
    page.screenshot(path=str(full), full_page=True)
    readme_image(full, "ui-progress-fr.png")

    # the course report
    french.goto(f"#/patients/{pid}/report")
    expect(
        page.get_by_role("heading", name=f"Rapport de suivi : patient {code}", exact=True)
    ).to_be_visible()
    expect(page.get_by_role("button", name="Imprimer", exact=True)).to_be_visible()
    expect(page.get_by_role("button", name="Changer la période", exact=True)).to_be_visible()
    expect(page.locator("#course-range")).to_contain_text("Toutes les séances · 2 séances")
    expect(page.locator(".report .facts").first).to_contain_text("bras droit")
    assert english_in(page, data=data) == []

    # the history of this patient
    french.goto(f"#/history?patient={pid}")
    expect(page.get_by_role("heading", name="Historique", exact=True)).to_be_visible()
    link = page.get_by_role("link", name=f"Séance {first['id']}", exact=True)
    listed = page.locator("tbody tr", has=link)
    expect(listed.locator(".badge")).to_have_text("terminée")
    expect(listed).to_contain_text("passif")
    expect(listed.get_by_role("link", name=f"Rapport de la séance {first['id']}")).to_be_visible()
    expect(page.get_by_text("2 séances", exact=True)).to_be_visible()
    assert english_in(page, data=data) == []

    # a session's record: saved, not yet signed off
    french.goto(f"#/history/{first['id']}")
    expect(
        page.get_by_role("heading", name=f"Séance {first['id']} · patient {code}", exact=True)
    ).to_be_visible()
    page.get_by_label("Douleur avant (0–10)", exact=True).fill("4")
    page.get_by_label("Fatigue (Borg CR10)", exact=True).select_option("3")
    expect(page.get_by_label("Fatigue (Borg CR10)", exact=True)).to_have_value("3")
    expect(page.locator("select[name=fatigue] option[value='0.5']")).to_have_text(
        "0,5 : Extrêmement faible (à peine perceptible)"
    )
    page.get_by_role("button", name="Enregistrer le dossier", exact=True).click()
    expect(page.get_by_text("Dossier enregistré.", exact=True)).to_be_visible()
    expect(page.locator("#sign-off")).to_have_text("Pas encore signé.")
    expect(page.get_by_role("button", name="Signer le dossier", exact=True)).to_be_enabled()
    expect(page.get_by_role("heading", name="Dossier clinique", exact=True)).to_be_visible()
    expect(page.locator(".session-dates")).to_contain_text("Commencée")
    assert english_in(page, data=data) == []  # the events timeline and safety summary too
