"""The browser UI's files (``static/``), checked as files: no server, no browser.

- every asset and module that ``index.html`` and the modules reference exists;
- no inline script and no inline event handler (the CSP allows ``'self'`` scripts only);
- nothing refers to an outside host (the clinic has no internet): a URL may only sit
  in a licence, in a comment of a vendored library, or be an XML namespace;
- the vendored files are the ones ``static/vendor/README.md`` names, byte for byte;
- the names the end-to-end tests rely on are in the pages.
"""

from __future__ import annotations

import hashlib
import re
from html.parser import HTMLParser
from pathlib import Path

import pytest

from .conftest import STATIC

OPTIONAL_MODULES = {"js/viewer.js"}  # the 3D viewer's module: imported guarded (view3d.js)
URL = re.compile(r"\b(?:https?|wss?|ftp)://[^\s\"'<>)]*", re.I)
XMLNS = re.compile(r"""xmlns(?::\w+)?\s*=\s*["']https?://www\.w3\.org/[^"']*["']""")
IMPORT = re.compile(
    r"""(?:^|[;\s])(?:import|export)\s[^;'"]*?\sfrom\s*["']([^"']+)["']"""
    r"""|\bimport\s*\(\s*["']([^"']+)["']\s*\)"""
    r"""|^\s*import\s*["']([^"']+)["']""",
    re.M,
)


class _Refs(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.refs: list[str] = []
        self.inline_scripts = 0
        self.handlers: list[str] = []
        self.ids: set[str] = set()
        self._in_script = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        self.handlers += [k for k in a if k.startswith("on")]
        if a.get("id"):
            self.ids.add(str(a["id"]))
        if tag == "script":
            self._in_script = True
            if a.get("src"):
                self.refs.append(str(a["src"]))
            else:
                self.inline_scripts += 1
        if tag == "link" and a.get("href"):
            self.refs.append(str(a["href"]))
        if tag in ("img", "iframe") and a.get("src"):
            self.refs.append(str(a["src"]))

    def handle_endtag(self, tag: str) -> None:
        if tag == "script":
            self._in_script = False


def _index() -> _Refs:
    parser = _Refs()
    parser.feed((STATIC / "index.html").read_text(encoding="utf-8"))
    return parser


def _modules() -> list[Path]:
    return sorted((STATIC / "js").rglob("*.js"))


def _imports(path: Path) -> list[str]:
    text = _strip_js_comments(path.read_text(encoding="utf-8"))
    return [next(g for g in m.groups() if g) for m in IMPORT.finditer(text)]


def _strip_js_comments(text: str) -> str:
    """Comments out (good enough for our own modules: no '//' inside their strings
    other than URLs built at run time, which the URL test treats separately)."""
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    return re.sub(r"(?m)(^|[^:\\])//.*$", r"\1", text)


def test_index_references_exist_and_are_local():
    refs = _index().refs
    assert "js/app.js" in refs and "css/app.css" in refs
    assert "vendor/uplot/uPlot.esm.js" in refs and "vendor/uplot/uPlot.min.css" in refs
    for ref in refs:
        assert not re.match(r"^[a-z]+:|^//", ref), f"{ref}: not a local file"
        assert (STATIC / ref).is_file(), f"index.html references {ref}, which is missing"


def test_every_import_resolves():
    seen = 0
    for module in _modules():
        for spec in _imports(module):
            assert spec.startswith("."), f"{module.name}: bare import {spec!r} (no bundler)"
            target = (module.parent / spec).resolve()
            rel = target.relative_to(STATIC.resolve()).as_posix()
            if rel in OPTIONAL_MODULES and not target.exists():
                continue
            assert target.is_file(), f"{module.relative_to(STATIC)} imports missing {spec}"
            seen += 1
    assert seen > 20  # the parser really found the imports


def test_every_routed_page_exists_and_renders():
    app = (STATIC / "js" / "app.js").read_text(encoding="utf-8")
    pages = re.findall(r'import\("\./(pages/[a-z_]+\.js)"\)', app)
    assert len(pages) >= 11, pages
    for page in set(pages):
        text = (STATIC / "js" / page).read_text(encoding="utf-8")
        assert re.search(r"^export (async )?function render\(", text, re.M), page
    routes = re.findall(r"\[/\^\\/([a-z]+)", app)
    assert {"login", "patients", "exercises", "sessions", "history"} <= set(routes)


def test_no_inline_script_or_handler():
    index = _index()
    assert index.inline_scripts == 0
    assert index.handlers == []
    for path in STATIC.rglob("*.html"):
        assert not re.search(r"<script(?![^>]*\bsrc=)[^>]*>", path.read_text(encoding="utf-8"))
    for module in _modules():  # nor markup strings that would carry one
        assert "innerHTML" not in module.read_text(encoding="utf-8"), module.name


def outside_references(text: str, suffix: str, vendored: bool) -> list[str]:
    """URLs in ``text`` that point outside, except an XML namespace and, in vendored
    code, a URL inside a comment."""
    text = XMLNS.sub("", text)
    found = []
    for line in text.splitlines():
        for m in URL.finditer(line):
            before = line[: m.start()].lstrip()
            in_comment = vendored and (
                before.startswith(("//", "*", "/*")) or "//" in before.split("://")[0]
            )
            if suffix in (".js", ".css") and in_comment:
                continue
            found.append(m.group(0))
    return found


def test_nothing_refers_to_an_outside_host():
    scanned = 0
    for path in sorted(STATIC.rglob("*")):
        if not path.is_file() or path.name.upper().startswith("LICENSE"):
            continue
        rel = path.relative_to(STATIC)
        vendored = rel.parts[0] == "vendor"
        bad = outside_references(path.read_text(encoding="utf-8"), path.suffix, vendored)
        assert bad == [], f"{rel} refers to {bad}"
        scanned += 1
    assert scanned >= 15


@pytest.mark.parametrize(
    ("text", "suffix", "vendored"),
    [
        ('<link href="https://cdn.example.org/x.css">', ".html", False),
        ('import x from "https://esm.sh/uplot";', ".js", False),
        ('const u = "https://cdn.example.org/a.js"; // loaded', ".js", True),
        ("@import url(http://fonts.example.org/f.css);", ".css", True),
        ("// ok in ours? no: https://example.org", ".js", False),
        ('new WebSocket("wss://relay.example.org/x")', ".js", False),
    ],
)
def test_the_outside_host_scan_bites(text, suffix, vendored):
    assert outside_references(text, suffix, vendored)


def test_the_scan_allows_namespaces_and_vendored_comments():
    svg = '<svg xmlns="http://www.w3.org/2000/svg"></svg>'
    assert outside_references(svg, ".svg", False) == []
    assert outside_references("// see https://example.org/a", ".js", True) == []
    assert outside_references(" * https://github.com/x (v1)", ".js", True) == []


def test_vendored_files_match_their_readme():
    readme = (STATIC / "vendor" / "README.md").read_text(encoding="utf-8")
    rows = re.findall(r"\| `([^`]+)` \| `([0-9a-f]{64})` \|", readme)
    assert {name for name, _ in rows} == {"uplot/uPlot.esm.js", "uplot/uPlot.min.css"}
    for name, digest in rows:
        data = (STATIC / "vendor" / name).read_bytes()
        assert hashlib.sha256(data).hexdigest() == digest, name
    assert (STATIC / "vendor" / "uplot" / "LICENSE").read_text().startswith("The MIT License")
    version = re.search(r"\| uPlot \| ([0-9.]+) \|", readme)
    assert version is not None
    head = (STATIC / "vendor" / "uplot" / "uPlot.esm.js").read_text(encoding="utf-8")[:400]
    assert f"(v{version.group(1)})" in head


def _all_text() -> str:
    return "\n".join(p.read_text(encoding="utf-8") for p in [STATIC / "index.html", *_modules()])


def test_the_end_to_end_contract_is_in_the_pages():
    text = _all_text()
    index = _index()
    assert {"estop", "main", "sign-out"} <= index.ids
    html = (STATIC / "index.html").read_text(encoding="utf-8")
    assert re.search(r'<button id="estop"[^>]*aria-keyshortcuts="Escape"[^>]*>STOP</button>', html)
    assert html.index('id="estop"') < html.index('class="skip"') < html.index("<nav")
    for nav in ("Patients", "Exercises", "New session", "History"):
        assert re.search(rf'<a href="#/[a-z/]+" data-nav="[a-z]+"[^>]*>{nav}</a>', html), nav
    assert re.search(r'<button type="button" id="sign-out"[^>]*>Sign out</button>', html)
    for literal in (
        '"Username"',
        '"Password"',
        '"Sign in"',
        '"Patient code"',
        '"Save patient"',
        '"Patient"',
        '"Mode"',
        '"Controller"',
        '"Clock"',
        '"Exercise"',
        '"Repetitions"',
        '"Speed"',
        '"Create session"',
        '"Start"',
        '"Re-arm"',
        'id: "session-state"',
        'id: "fault"',
        'id: "loop-health"',
        'id: "error-plots"',
        'id: "torque-plot"',
        'id: "viewer-box"',
        "window.exorehab = { frames: 0, plotUpdates: 0 }",
        "<noscript>",
    ):
        assert literal in text, literal
    # the token lives in sessionStorage (gone with the tab); the one thing a browser
    # keeps is the language it last showed (i18n.js), before anyone signs in
    assert "sessionStorage" in text
    for module in _modules():
        if module.name != "i18n.js":
            assert "localStorage" not in module.read_text(encoding="utf-8"), module
    i18n = (STATIC / "js" / "i18n.js").read_text(encoding="utf-8")
    assert re.findall(r"localStorage\?\.(\w+)Item\((\w+)", i18n) == [
        ("get", "STORE_KEY"),
        ("set", "STORE_KEY"),
    ]


def _js_string_array(source: str, name: str) -> list[str]:
    """The strings of ``export const <name> = [ ... ];`` in a module's source."""
    m = re.search(rf"export const {name} = \[(.*?)\];", source, re.S)
    assert m is not None, f"no array {name}"
    return re.findall(r'"([^"]*)"', m[1])


def test_the_pages_name_the_joints_as_the_api_does():
    """The joint names are written twice, once for the API's messages
    (``app.server.validation.JOINT_NAMES``) and once for the pages
    (``static/js/lang/en.js`` ``joint.name.*``), and must stay the same; the short
    names are their first word."""
    from app.server.validation import JOINT_NAMES

    from .test_i18n import catalogue

    en = catalogue("en")
    assert [en[f"joint.name.{j}"] for j in range(len(JOINT_NAMES))] == list(JOINT_NAMES)
    dom = (STATIC / "js" / "dom.js").read_text(encoding="utf-8")
    assert _js_string_array(dom, "JOINT_SHORT") == [n.split()[0] for n in JOINT_NAMES]


def test_every_stylesheet_closes_every_block_it_opens():
    """A rule left open swallows every rule after it (a merge once dropped one ``}``:
    the polish rules that followed stopped applying). Comments and strings aside, the
    braces nest and balance."""
    for css in sorted((STATIC / "css").rglob("*.css")):
        text = re.sub(r"/\*.*?\*/", "", css.read_text(encoding="utf-8"), flags=re.S)
        text = re.sub(r'"(?:\\.|[^"\\])*"|\'(?:\\.|[^\'\\])*\'', '""', text)
        depth = 0
        for line_no, line in enumerate(text.splitlines(), 1):
            for ch in line:
                depth += {"{": 1, "}": -1}.get(ch, 0)
                assert depth >= 0, f"{css.name}:{line_no}: a '}}' closes nothing"
        assert depth == 0, f"{css.name}: {depth} block(s) never closed"
