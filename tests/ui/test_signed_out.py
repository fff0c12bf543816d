"""A page signed out while it works: a request it then sends carries no token and
answers 401 "Not authenticated"; that error is flagged ``signedOut`` so that ``failure``
does not cover the login page's reason with it (CI run 48, loaded, showed "Not
authenticated." on the login instead of "Signed out …"). Node runs ``api.js`` with a
stubbed ``fetch``."""

from __future__ import annotations

import json
import shutil
import subprocess

import pytest

from .conftest import STATIC

NODE_SCRIPT = """
const store = new Map();
globalThis.window = globalThis;
globalThis.sessionStorage = {
  getItem: (k) => (store.has(k) ? store.get(k) : null),
  setItem: (k, v) => store.set(k, String(v)),
  removeItem: (k) => store.delete(k),
};
globalThis.localStorage = globalThis.sessionStorage;
const sent = [];
globalThis.fetch = async (url, init) => {
  sent.push(Boolean(init.headers.Authorization));
  return new Response(JSON.stringify({ detail: "Not authenticated" }), {
    status: 401, headers: { "Content-Type": "application/json" },
  });
};
const api = await import(process.argv[1]);
const out = {};
const seen = (e) => ({ status: e.status, signedOut: Boolean(e.signedOut) });
try { await api.get("/sessions"); } catch (e) { out.without = seen(e); }
sessionStorage.setItem("exorehab.token", "a.b.c");
try { await api.get("/sessions"); } catch (e) { out.with = seen(e); }
out.sent = sent;
console.log(JSON.stringify(out));
"""


@pytest.mark.skipif(shutil.which("node") is None, reason="Node.js is not installed")
def test_a_401_for_a_request_sent_without_a_token_is_flagged_signed_out() -> None:
    out = subprocess.run(
        ["node", "--input-type=module", "-e", NODE_SCRIPT, (STATIC / "js" / "api.js").as_uri()],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    got = json.loads(out.stdout)
    assert got["sent"] == [False, True]  # the second one carried the token
    assert got["without"] == {"status": 401, "signedOut": True}
    assert got["with"] == {"status": 401, "signedOut": False}  # a real 401: the page's


def test_failure_leaves_a_signed_out_error_to_the_login() -> None:
    text = (STATIC / "js" / "dom.js").read_text(encoding="utf-8")
    body = text[text.index("export function failure(") :].split("\n}\n", 1)[0]
    assert "err.signedOut) return" in body
