"""The API's own messages in the language the request asks for (English or French).

The dashboard sends ``Accept-Language`` with the user's choice (static/js/api.js);
scripts that send none get English, word for word as before.

- ``LanguageMiddleware`` (pure ASGI, outermost but one in ``app.create_app``) reads the
  request's ``Accept-Language`` (``parse_accept_language``: q-values, ``fr-CA`` → ``fr``,
  anything unknown → ``en``) and sets ``current`` for the request. A context variable,
  not a parameter: the messages are made deep in validation code that knows nothing of
  requests, and contextvars follow the request into the threadpool FastAPI runs sync
  endpoints in (``anyio.to_thread`` copies the context; tests/server/test_i18n_messages
  checks it). Work outside a request (workers, the CLI) is English.
- ``tr(msgid, **params)``: the English template is the key (the code reads as the
  English message it sends); the French templates are one dict, ``lang_fr.MESSAGES``.
  A dict rather than gettext's .po/.mo: one language, no build step, and the test scan
  (every ``tr()`` literal has a French entry with the same placeholders; no entry is
  unused) does what ``msgfmt --check`` would. Placeholders are ``str.format``'s.
- Numbers in messages: ``number()`` writes the request's decimal mark ("150,5" in
  French); ``validation.plain_degrees`` and its kin use it.
- Words the dashboard also shows (joints, session states) come from ``lang_fr`` too;
  tests hold them equal to static/js/lang/fr.js.
"""

from __future__ import annotations

import re
from collections.abc import Awaitable, Callable, MutableMapping
from contextvars import ContextVar
from typing import Any

from ..reasons import N_
from . import lang_fr
from .models import LANGUAGES

__all__ = [
    "LANGUAGES",
    "N_",
    "LanguageMiddleware",
    "current",
    "fmt",
    "number",
    "parse_accept_language",
    "tr",
    "use",
    "words",
]

DEFAULT = "en"
_language: ContextVar[str] = ContextVar("exorehab_language", default=DEFAULT)
_CATALOGUES: dict[str, dict[str, str]] = {"fr": lang_fr.MESSAGES}
_RANGE = re.compile(r"^([A-Za-z]{1,8})(?:-[A-Za-z0-9]{1,8})*$")


def current() -> str:
    """The language of the request being served (``"en"`` outside a request)."""
    return _language.get()


def use(language: str) -> Any:
    """Set the current language (a token for ``_language.reset``); tests and the
    middleware."""
    return _language.set(language if language in LANGUAGES else DEFAULT)


def parse_accept_language(header: str | None) -> str:
    """The best of ``LANGUAGES`` for an ``Accept-Language`` header (RFC 9110 §12.5.4):
    the highest q first (ties: the earlier), a region ignored (``fr-CA`` → ``fr``),
    ``q=0`` refused, ``*`` the default; anything unreadable is skipped; ``en`` when
    nothing matches."""
    if not header:
        return DEFAULT
    best: tuple[float, int, str] | None = None
    for i, part in enumerate(header.split(",")[:32]):  # bounded: a header is untrusted
        tag, *params = (p.strip() for p in part.split(";"))
        q = 1.0
        for param in params:
            name, _, value = param.partition("=")
            if name.strip().lower() == "q":
                try:
                    q = float(value)
                except ValueError:
                    q = -1.0
                if not 0.0 <= q <= 1.0:  # nan fails both comparisons
                    q = -1.0
        if q <= 0.0:
            continue
        if tag == "*":
            lang = DEFAULT
        else:
            match = _RANGE.match(tag)
            if match is None or match.group(1).lower() not in LANGUAGES:
                continue
            lang = match.group(1).lower()
        if best is None or (-q, i) < (-best[0], best[1]):
            best = (q, i, lang)
    return DEFAULT if best is None else best[2]


def tr(msgid: str, **params: Any) -> str:
    """``msgid`` (the English template) in the request's language, ``{name}`` filled
    from ``params`` (``str.format``). A missing French entry falls back to English (the
    test scan makes sure none is missing)."""
    template = _CATALOGUES.get(current(), {}).get(msgid, msgid)
    return template.format(**params) if params else template


def number(value: float, digits: int = 1, *, fixed: bool = False) -> str:
    """``value`` to ``digits`` decimals as the request's language writes it: trailing
    zeros dropped unless ``fixed`` (``150``, ``95.5``; French ``95,5``), never ``-0``."""
    text = f"{value:.{digits}f}"
    if not fixed and "." in text:
        text = text.rstrip("0").rstrip(".")
    if text.lstrip("-").strip("0.") == "":
        text = "0" if not fixed else text.lstrip("-")
    return text.replace(".", ",") if current() == "fr" else text


def fmt(value: float, spec: str = "g") -> str:
    """``format(value, spec)`` with the request's decimal mark (``"2,5"`` in French)."""
    text = format(value, spec)
    return text.replace(".", ",") if current() == "fr" else text


def words(table: str, key: str) -> str:
    """A word of one of ``lang_fr``'s tables (``"state"``: a session's state) in the
    request's language; the key itself in English."""
    if current() == "fr":
        return lang_fr.WORDS[table].get(key, key)
    return key


Scope = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[MutableMapping[str, Any]]]
Send = Callable[[MutableMapping[str, Any]], Awaitable[None]]


class LanguageMiddleware:
    """Sets the request's language from its ``Accept-Language`` for everything inside
    (HTTP and WebSocket); a pure ASGI middleware, so the endpoint runs in its context."""

    def __init__(self, app: Callable[[Scope, Receive, Send], Awaitable[None]]) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        header = None
        for name, value in scope.get("headers") or ():
            if name == b"accept-language":
                header = value.decode("latin-1")
                break
        token = use(parse_accept_language(header))
        try:
            await self.app(scope, receive, send)
        finally:
            _language.reset(token)
