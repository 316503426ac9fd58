"""A console served beyond loopback asks each tab for the operator token (issue 15, item 7), and
on the secure bus a loopback page too unless ``--trust-loopback`` (issue 25): the pure rule
(console.inputs.TabTokens) and where the token comes from (console.app)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from console.app import TOKEN_ENV, operator_token
from console.inputs import InputConfigError, TabTokens

TOKEN = "an-operator-token-of-this-test"


def test_on_loopback_every_tab_is_trusted_and_no_token_is_asked():
    t = TabTokens(None)
    assert not t.required and t.trusted(1) and t.trusted(None)


def test_beyond_loopback_a_tab_watches_until_it_gives_the_token():
    t = TabTokens(TOKEN)
    assert t.required and not t.trusted(1) and not t.trusted(None)
    assert not t.offer(1, "guess-guess-guess-guess")
    assert not t.trusted(1)
    assert t.offer(1, f"  {TOKEN}\n")  # pasted with white space
    assert t.trusted(1) and not t.trusted(2)  # per tab: another tab still watches
    t.forget(1)  # the tab closed: a new tab with the same id asks again
    assert not t.trusted(1)


def test_a_short_token_is_refused():
    with pytest.raises(InputConfigError, match="16"):
        TabTokens("short")


def test_where_the_token_comes_from(tmp_path, monkeypatch):
    monkeypatch.delenv(TOKEN_ENV, raising=False)
    assert operator_token("127.0.0.1", None) is None
    assert operator_token("localhost", None) is None
    assert operator_token("::1", None) is None
    made = operator_token("0.0.0.0", None)
    assert made is not None and len(made) >= 16 and made != operator_token("0.0.0.0", None)
    assert operator_token("robot.lab", None) is not None  # a host name: reachable from elsewhere
    f = tmp_path / "token"
    f.write_text(TOKEN + "\n")
    assert operator_token("0.0.0.0", str(f)) == TOKEN
    assert operator_token("127.0.0.1", str(f)) == TOKEN  # asked for on loopback too when given
    monkeypatch.setenv(TOKEN_ENV, TOKEN)
    assert operator_token("0.0.0.0", None) == TOKEN
    with pytest.raises(InputConfigError, match="cannot read"):
        operator_token("0.0.0.0", str(tmp_path / "missing"))


def test_on_the_secure_bus_a_loopback_page_asks_for_the_token_unless_trusted(tmp_path, monkeypatch):
    """Issue 25: on the secure bus every local process reaches a loopback page, certificate or
    not: the token is asked there too; --trust-loopback (loopback only) waives it."""
    monkeypatch.delenv(TOKEN_ENV, raising=False)
    for host in ("127.0.0.1", "localhost", "::1"):
        made = operator_token(host, None, secure=True)
        assert made is not None and len(made) >= 16
        assert operator_token(host, None, secure=True, trust_loopback=True) is None
        assert operator_token(host, None, trust_loopback=True) is None
    assert operator_token("127.0.0.1", None, secure=False) is None  # the plain bus: as before
    with pytest.raises(InputConfigError, match="beyond loopback"):
        operator_token("0.0.0.0", None, secure=True, trust_loopback=True)
    f = tmp_path / "token"
    f.write_text(TOKEN)
    with pytest.raises(InputConfigError, match="--operator-token-file"):
        operator_token("127.0.0.1", str(f), secure=True, trust_loopback=True)
    monkeypatch.setenv(TOKEN_ENV, TOKEN)
    assert operator_token("127.0.0.1", None, secure=True) == TOKEN


def test_the_console_refuses_to_trust_loopback_for_a_page_served_beyond_it():
    run = subprocess.run(
        [sys.executable, "-m", "console", "--trust-loopback", "--host", "0.0.0.0", "--no-gamepad"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 2
    assert "--trust-loopback" in run.stderr and "beyond loopback" in run.stderr
    assert "open http" not in run.stdout  # nothing served
