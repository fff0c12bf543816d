"""The dashboard's languages (static/js/i18n.js, static/js/lang/{en,fr}.js).

- the catalogues: the same keys, the same {placeholders}, plurals with an ``other``;
- every key a page asks for (``t("…")``, ``data-i18n``) is in English, so none shows
  as its bare key; a key built at run time (``t(`mode.name.${id}`)``) has its prefix
  in the catalogue;
- t() itself, in Node: parameters, French numbers ("2,5"), plurals by the language's
  rules, the tables (JOINT_WORDS[3]) read in the current language.
"""

from __future__ import annotations

import functools
import json
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

from .conftest import STATIC
from .test_static import _strip_js_comments

JS = STATIC / "js"
NODE = shutil.which("node")
needs_node = pytest.mark.skipif(NODE is None, reason="Node.js is not installed")
LANGUAGES = ("en", "fr")
PLACEHOLDER = re.compile(r"\{(\w+)\}")


def _node(script: str, *args: str) -> Any:
    assert NODE is not None
    done = subprocess.run(
        [NODE, "--input-type=module", "-e", script, *args],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    return json.loads(done.stdout)


@functools.cache
def catalogue(lang: str) -> dict[str, Any]:
    """The catalogue of ``lang`` as Node reads it (the module, not a regex of it)."""
    if NODE is None:
        pytest.skip("Node.js is not installed")
    script = "const m = await import(process.argv[1]); console.log(JSON.stringify(m.default));"
    result: dict[str, Any] = _node(script, str(JS / "lang" / f"{lang}.js"))
    return result


def _placeholders(text: Any) -> set[str]:
    texts = text.values() if isinstance(text, dict) else [text]
    return {name for t in texts for name in PLACEHOLDER.findall(t)}


@needs_node
def test_the_languages_have_the_same_keys_and_placeholders():
    en, fr = catalogue("en"), catalogue("fr")
    assert sorted(set(en) - set(fr)) == [], "keys missing in French"
    assert sorted(set(fr) - set(en)) == [], "keys only in French"
    for key, text in en.items():
        assert isinstance(text, str | dict), key
        if isinstance(text, dict):
            assert "other" in text and isinstance(fr[key], dict) and "other" in fr[key], key
        assert _placeholders(fr[key]) == _placeholders(text), key
        assert text and fr[key], key


def _sources() -> list[Path]:
    return [
        p for p in sorted(JS.rglob("*.js")) if p.parent.name != "lang" and "vendor" not in p.parts
    ]


CALL = re.compile(r"""\bt\(\s*(?:"([^"]+)"|'([^']+)'|`([^`]+)`)""")
DATA = re.compile(r"""data-i18n(?:-attr)?="([^"]+)\"""")


def _asked() -> tuple[set[str], set[str]]:
    """(keys asked for literally, prefixes of keys built at run time)."""
    keys: set[str] = set()
    prefixes: set[str] = set()
    for path in _sources():
        for m in CALL.finditer(_strip_js_comments(path.read_text(encoding="utf-8"))):
            literal = m[1] or m[2] or m[3]
            if "${" in literal:
                prefixes.add(literal.split("${")[0])
            else:
                keys.add(literal)
    for html in STATIC.glob("*.html"):
        for m in DATA.finditer(html.read_text(encoding="utf-8")):
            for part in m[1].split(","):
                keys.add(part.split(":")[-1].strip())
    return keys, prefixes


@needs_node
def test_every_key_a_page_asks_for_is_in_the_catalogue():
    en = catalogue("en")
    keys, prefixes = _asked()
    assert {"app.nav.patients", "error.correct", "app.expired"} <= keys  # the scan sees calls
    assert {"controller.", "mode.name."} <= prefixes
    assert sorted(keys - set(en)) == []
    for prefix in prefixes:
        assert any(k.startswith(prefix) for k in en), prefix


T_SCRIPT = """
globalThis.window = globalThis;
const i18n = await import(process.argv[1]);
const words = await import(process.argv[2]);
const out = {};
for (const lang of ["en", "fr"]) {
  i18n.setLanguage(lang);
  out[lang] = {
    lang: i18n.language(),
    fields: [1, 3].map((n) => i18n.t("error.correct", { n })),
    number: i18n.formatNumber(2.5, 2),
    minusZero: i18n.formatNumber(-0.0001, 1),
    missing: i18n.formatNumber(null),
    param: i18n.t("error.status.other", { status: 418 }),
    decimal: i18n.t("plan.paceSlower", { speed: 0.5 }),
    elbow: words.JOINT_WORDS[3],
    joints: words.JOINT_WORDS.map((w) => w).length,
    title: words.jointTitle(3),
    mode: words.MODE_WORDS.passive,
    modeKeys: Object.keys(words.MODE_WORDS),
    plan: words.planItem("X", 3, 1, 10),
  };
}
i18n.setLanguage("xx");
out.unknown = i18n.language();
console.log(JSON.stringify(out));
"""


@needs_node
def test_t_speaks_the_current_language():
    got = _node(T_SCRIPT, str(JS / "i18n.js"), str(JS / "words.js"))
    en, fr = got["en"], got["fr"]
    assert en["fields"] == [
        "Please correct the marked field.",
        "Please correct the 3 marked fields.",
    ]
    assert fr["fields"] == [
        "Veuillez corriger le champ signalé.",
        "Veuillez corriger les 3 champs signalés.",
    ]
    assert (en["number"], fr["number"]) == ("2.50", "2,50")
    assert en["minusZero"] == "0.0" and fr["minusZero"] == "0,0"
    assert en["missing"] == fr["missing"] == "—"
    assert en["param"] == "The server answered with an error (418)."
    assert (en["decimal"], fr["decimal"]) == ("speed 0.5 (slower)", "vitesse 0,5 (plus lente)")
    assert (en["elbow"], fr["elbow"]) == ("Elbow", "Coude")
    assert en["joints"] == fr["joints"] == 7
    assert (en["title"], fr["title"]) == ("Elbow (J4)", "Coude (J4)")
    assert fr["mode"].startswith("passif") and en["mode"].startswith("passive")
    assert en["modeKeys"] == fr["modeKeys"] == ["passive", "active", "assistive"]
    assert en["plan"] == "X × 3 at speed 1 (as designed), 10 s rest between"
    assert fr["plan"] == "X × 3 à vitesse 1 (telle que conçue), 10 s de repos entre chacune"
    assert got["unknown"] == "en"
