"""The station's access token: made at random, compared in constant time, found in a request's query or cookie."""

from __future__ import annotations

import string

import pytest

from twinscope.app.station.access import (
    AccessError,
    check_token,
    cookie_name,
    needs_token,
    new_token,
    request_token,
    station_token,
    token_matches,
)


def test_a_new_token_is_url_safe_long_and_new_each_time() -> None:
    tokens = {new_token() for _ in range(50)}
    assert len(tokens) == 50
    for token in tokens:
        assert len(token) >= 43  # 32 random bytes in base64
        assert set(token) <= set(string.ascii_letters + string.digits + "-_")
        assert check_token(token) == token  # what serve makes, serve would take


def test_only_the_exact_token_matches() -> None:
    token = "Abcdefghijklmnop-_12345"
    assert token_matches(token, token)
    assert token_matches(token.encode(), token)
    for other in (None, "", token[:-1], token + "x", token.lower(), " " + token, "ä" * len(token)):
        assert not token_matches(other, token), other
    assert not token_matches("", "")  # no token is never the token


def test_a_given_token_must_be_long_and_plain() -> None:
    with pytest.raises(AccessError, match="16 to 64 characters long, got 5"):
        check_token("short")
    with pytest.raises(AccessError, match=r"letters, digits and - _ \. ~ only, got '&;'"):
        check_token("abcdefghijklmnop;&")


def test_loopback_names_need_no_token_every_other_address_does() -> None:
    for host in ("127.0.0.1", "localhost", "::1"):
        assert not needs_token(host) and station_token(host, None) is None
    for host in ("127.0.0.2", "0.0.0.0", "::", "192.168.1.20"):
        assert needs_token(host)
        made = station_token(host, None)
        assert made is not None and len(made) >= 43
    assert station_token("127.0.0.1", "abcdefghijklmnopq") == "abcdefghijklmnopq"  # given: required on loopback too


def test_the_token_comes_from_the_query_first_then_the_cookie_of_the_port() -> None:
    cookie = cookie_name(8080)
    assert request_token("/?token=abc&x=1", [], cookie) == ("abc", True)
    assert request_token("/index.html?x=1", [f"other=1; {cookie}=def"], cookie) == ("def", False)
    assert request_token("/?token=abc", [f"{cookie}=def"], cookie) == ("abc", True)
    assert request_token("/", [f"{cookie_name(8081)}=def"], cookie) == (None, False)  # another station's cookie
    assert request_token("/", ['bad"cookie'], cookie) == (None, False)
    assert request_token("/", [], cookie) == (None, False)
