"""Access to the training station: the access token of a station opened to the network.

``twinscope serve`` on a loopback name (127.0.0.1, localhost, ::1) needs no token; on any other
address (127.0.0.2 included) it requires one, generated at start (:func:`new_token`) or given with
``--token``. The page takes it from the address the station prints (``/?token=...``) and keeps it in
a cookie (:func:`cookie_name`) that the browser sends with the page's websocket; every HTTP request
and websocket handshake is checked with :func:`request_token` and :func:`token_matches`. The network
haptic device checks its datagrams' token with the same :func:`token_matches`.
"""

from __future__ import annotations

import hmac
import secrets
import string
from collections.abc import Iterable
from http.cookies import CookieError, SimpleCookie
from urllib.parse import parse_qs, urlsplit

from twinscope.twin.errors import TwinscopeError

__all__ = [
    "LOOPBACK",
    "MIN_TOKEN_CHARS",
    "AccessError",
    "check_token",
    "cookie_name",
    "needs_token",
    "new_token",
    "request_token",
    "station_token",
    "token_matches",
]

LOOPBACK = ("127.0.0.1", "localhost", "::1")  # hosts a station serves without a token
TOKEN_BYTES = 32  # random bytes of a generated token (43 URL-safe characters)
MIN_TOKEN_CHARS = 16  # a token given with --token is at least this long
MAX_TOKEN_CHARS = 64  # the network device protocol's token field (twinscope.app.devices.network.TOKEN_BYTES)
TOKEN_CHARS = frozenset(string.ascii_letters + string.digits + "-_.~")  # unreserved in a URL, plain in a cookie
QUERY_KEY = "token"


class AccessError(TwinscopeError):
    """A token given by the user cannot be used (too short, characters a URL would escape)."""


def new_token() -> str:
    """A fresh random access token (URL-safe)."""
    return secrets.token_urlsafe(TOKEN_BYTES)


def token_matches(given: str | bytes | None, expected: str) -> bool:
    """Whether `given` is the access token, compared in constant time; None or empty never matches."""
    if not given or not expected:
        return False
    given_bytes = given if isinstance(given, bytes) else given.encode("utf-8", "surrogateescape")
    return hmac.compare_digest(given_bytes, expected.encode("utf-8"))


def check_token(token: str) -> str:
    """A user's token as given, or AccessError naming what is wrong with it."""
    if not MIN_TOKEN_CHARS <= len(token) <= MAX_TOKEN_CHARS:
        raise AccessError(f"--token must be {MIN_TOKEN_CHARS} to {MAX_TOKEN_CHARS} characters long, got {len(token)}")
    bad = sorted(set(token) - TOKEN_CHARS)
    if bad:
        raise AccessError(f"--token may hold letters, digits and - _ . ~ only, got {''.join(bad)!r}")
    return token


def needs_token(host: str) -> bool:
    """Whether a station listening on `host` requires the token (every address but the loopback names)."""
    return host not in LOOPBACK


def station_token(host: str, given: str | None) -> str | None:
    """The token a station on `host` requires: the given one (checked), a new one off loopback, else None."""
    if given is not None:
        return check_token(given)
    return new_token() if needs_token(host) else None


def cookie_name(port: int) -> str:
    """The cookie that keeps the token of the station on `port` (cookies are per host, not per port)."""
    return f"twinscope-token-{port}"


def request_token(path: str, cookie_headers: Iterable[str], cookie: str) -> tuple[str | None, bool]:
    """The token an HTTP request carries, and whether it came in the query (``?token=``) rather than the cookie."""
    query = parse_qs(urlsplit(path).query).get(QUERY_KEY)
    if query:
        return query[0], True
    for header in cookie_headers:
        jar: SimpleCookie = SimpleCookie()
        try:
            jar.load(header)
        except CookieError:
            continue
        if cookie in jar:
            return jar[cookie].value, False
    return None, False
