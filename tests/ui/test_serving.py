"""The server serves the UI at ``/`` (``app.server.ui``): types, headers, and the API's
paths left alone (an unknown ``/api`` path is still FastAPI's JSON 404)."""

from __future__ import annotations

import shutil
from html.parser import HTMLParser

import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError

from app.server import Settings, create_app
from app.server import ui as ui_module

from .conftest import STATIC

TYPES = {
    ".js": ("text/javascript", "application/javascript"),
    ".css": ("text/css",),
    ".svg": ("image/svg+xml",),
    ".html": ("text/html",),
}


class _Assets(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.assets: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        ref = a.get("src") if tag == "script" else a.get("href") if tag == "link" else None
        if ref:
            self.assets.append(ref)


def _media(response) -> str:
    return response.headers["content-type"].split(";")[0].strip()


def test_index_is_served_with_the_csp_and_security_headers(client: TestClient):
    r = client.get("/")
    assert r.status_code == 200
    assert _media(r) == "text/html"
    assert "<title>exorehab</title>" in r.text
    csp = r.headers["content-security-policy"]
    assert (
        "script-src 'self'" in csp
        and "'unsafe-inline'" not in csp.split("script-src")[1].split(";")[0]
    )
    assert "default-src 'self'" in csp
    assert r.headers["x-content-type-options"] == "nosniff"
    assert r.headers["cache-control"] == "no-cache"
    assert "set-cookie" not in r.headers
    assert client.get("/index.html").text == r.text


def test_every_asset_of_index_is_served_with_its_type(client: TestClient):
    parser = _Assets()
    parser.feed(client.get("/").text)
    assert len(parser.assets) >= 5
    modules = [p.relative_to(STATIC).as_posix() for p in (STATIC / "js").rglob("*.js")]
    for ref in [*parser.assets, *modules]:
        r = client.get(f"/{ref}")
        assert r.status_code == 200, ref
        suffix = "." + ref.rsplit(".", 1)[1]
        assert _media(r) in TYPES[suffix], (ref, r.headers["content-type"])
        assert "content-security-policy" in r.headers


def test_a_file_revalidates_with_its_etag(client: TestClient):
    first = client.get("/js/app.js")
    again = client.get("/js/app.js", headers={"If-None-Match": first.headers["etag"]})
    assert again.status_code == 304


@pytest.mark.parametrize(
    "path",
    ["/api", "/api/", "/api/nope", "/api/v1/nope", "/api/v1/patients/1/nope", "/api/index.html"],
)
def test_unknown_api_paths_are_json_404s(client: TestClient, path: str):
    r = client.get(path)
    assert r.status_code == 404
    assert _media(r) == "application/json"
    assert r.json() == {"detail": "Not Found"}


def test_a_wrong_method_on_an_api_route_is_still_405(client: TestClient):
    r = client.get("/api/v1/sessions/1/start")  # a POST-only route
    assert r.status_code == 405
    assert r.headers["allow"] == "POST"


def test_the_api_and_probes_still_answer(client: TestClient):
    assert client.get("/healthz").json() == {"status": "ok"}
    assert client.get("/api/v1/users/me").status_code == 401
    assert client.get("/openapi.json").status_code == 200


@pytest.mark.parametrize(
    "path", ["/nope.js", "/js/nope.js", "/..%2fpyproject.toml", "/../README.md"]
)
def test_unknown_and_outside_files_are_404(client: TestClient, path: str):
    r = client.get(path)
    assert r.status_code == 404
    assert "[project]" not in r.text and "# exorehab" not in r.text


def test_a_configured_folder_is_served(tmp_path):
    ui = tmp_path / "ui"
    shutil.copytree(STATIC, ui)
    (ui / "index.html").write_text("<!doctype html><title>copied</title>", encoding="utf-8")
    (ui / "api").mkdir()
    (ui / "api" / "leak.txt").write_text("not the API's", encoding="utf-8")
    settings = Settings(data_dir=tmp_path / "data", static_dir=ui)
    with TestClient(create_app(settings, runtime=None)) as c:
        assert "copied" in c.get("/").text
        assert c.get("/vendor/uplot/uPlot.esm.js").status_code == 200
        r = c.get("/api/leak.txt")  # /api is the API's, even where the folder has a file
        assert r.status_code == 404 and r.json() == {"detail": "Not Found"}


def test_the_setting_refuses_a_folder_without_index(tmp_path, monkeypatch):
    with pytest.raises(ValidationError, match=r"holds no index\.html"):
        Settings(data_dir=tmp_path / "data", static_dir=tmp_path)
    monkeypatch.setenv("EXOREHAB_STATIC_DIR", str(tmp_path / "missing"))
    with pytest.raises(ValidationError, match=r"holds no index\.html"):
        Settings(data_dir=tmp_path / "data")


def test_without_a_ui_the_api_alone_is_served(tmp_path, monkeypatch):
    """A non-editable install without EXOREHAB_STATIC_DIR has no source tree to find."""
    monkeypatch.setattr(ui_module, "SOURCE_STATIC", tmp_path / "site-packages" / "static")
    assert ui_module.ui_dir(None) is None
    settings = Settings(data_dir=tmp_path / "data")
    with TestClient(create_app(settings, runtime=None)) as c:
        r = c.get("/")
        assert r.status_code == 404 and r.json() == {"detail": "Not Found"}
        assert c.get("/healthz").status_code == 200


def test_the_source_tree_is_found_by_default():
    assert ui_module.ui_dir(None) == STATIC


def test_a_route_added_later_is_not_shadowed(settings):
    app = create_app(settings, runtime=None)
    app.add_api_route("/later", lambda: {"later": True})
    with TestClient(app) as c:
        assert c.get("/later").json() == {"later": True}
        assert c.get("/").status_code == 200
