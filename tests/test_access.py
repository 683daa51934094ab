"""A team dashboard is read-only for viewers: every editing action is refused where it acts, until sign-in.

AppTest runs the real router with ``server.address`` set beyond loopback, against a store
holding a finished and a cancelled experiment; a real browser checks the same on a real
server bound to 0.0.0.0.
"""

from __future__ import annotations

import itertools
import json
import os
import re

import pytest
from playwright.sync_api import expect, sync_playwright
from streamlit import config
from streamlit.testing.v1 import AppTest

from engine.spec import ExperimentSpec
from engine.store import Store
from engine.store.access import (
    PASSWORD_FILE,
    SHARED_KEY,
    Throttle,
    check_password,
    client_address,
    set_password,
    trusted_proxies,
)
from tests.conftest import ROOT, TINY_SPEC
from tests.fixtures.browser import CHROMIUM, CHROMIUM_ARGS, wait_until_idle
from tests.fixtures.server import streamlit_server

PASSWORD = "correct horse battery"


@pytest.fixture
def team_store(tmp_path, monkeypatch):
    root = tmp_path / "store"
    with Store(root) as store:
        spec = ExperimentSpec.parse(TINY_SPEC)
        store.create_experiment(spec.to_dict(), spec.spec_hash, status="done")
        store.create_experiment({**spec.to_dict(), "name": "second"}, "other", status="cancelled")
    set_password(root, PASSWORD)
    monkeypatch.setenv("CURRIGRAPH_STORE", str(root))
    monkeypatch.setenv("CURRIGRAPH_NO_WORKER", "1")
    from dashboard import access

    monkeypatch.setattr(access, "THROTTLE", Throttle())  # each test's sign-ins start with no failures behind them
    before = config.get_option("server.address")
    config.set_option("server.address", "0.0.0.0")
    yield root
    config.set_option("server.address", before)


def page(path: str, **query) -> AppTest:
    at = AppTest.from_file(str(ROOT / "app.py"), default_timeout=60)
    at.run()
    at.query_params = {k: str(v) for k, v in query.items()}
    at.switch_page(path)
    at.run()
    assert not at.exception, [e.value for e in at.exception]
    return at


def errors(at: AppTest) -> list[str]:
    return [e.value for e in at.error]


def test_the_password_is_an_owner_only_scrypt_hash(tmp_path):
    path = set_password(tmp_path, PASSWORD)
    record = json.loads(path.read_text())
    assert path.name == PASSWORD_FILE and record["kdf"] == "scrypt" and PASSWORD not in path.read_text()
    assert oct(os.stat(path).st_mode & 0o777) == "0o600"
    assert check_password(tmp_path, PASSWORD) and not check_password(tmp_path, PASSWORD + "!")
    assert not check_password(tmp_path / "none", PASSWORD), "no password set: nobody signs in"
    record["n"] = 2**40
    path.write_text(json.dumps(record))
    assert not check_password(tmp_path, PASSWORD), "a tampered cost is refused, not computed"
    with pytest.raises(ValueError, match="at least 8"):
        set_password(tmp_path, "short")


def test_a_viewer_sees_every_editing_button_disabled(team_store):
    for path, query in [("pages/curves.py", {"experiment": 1}), ("pages/report.py", {"experiment": 1})]:
        page(path, **query)  # reading works
    at = page("pages/experiments.py", experiment=2)
    assert next(b for b in at.button if b.label == "Delete…").disabled
    assert all(b.disabled for b in at.button if b.label == "Run this example")
    runs = page("pages/runs.py", experiment=2)
    assert runs.button(key="runs.resume").disabled
    setup = page("pages/setup.py")
    assert setup.button(key="setup.launch").disabled
    # beside each greyed-out control, one line says what an editor can do there (not only a hover)
    said = lambda at: [c.value for c in at.caption if "An editor can" in c.value]  # noqa: E731
    assert any("delete experiments" in c for c in said(at)) and any("run these examples" in c for c in said(at))
    assert any("cancel or resume this run" in c for c in said(runs))
    assert any("launch this spec" in c for c in said(setup))
    assert all("sign in as editor in the sidebar" in c for c in said(at) + said(runs) + said(setup))


def act(which: str, editor: bool = False) -> AppTest:
    """Run one editing action of ``dashboard.launching`` in a real script run, as a page would."""

    def script(which: str, editor: bool) -> None:
        import streamlit as st

        from dashboard import launching
        from dashboard.access import EDITOR, refusals_shown
        from dashboard.common import get_store
        from engine.spec import ExperimentSpec
        from engine.store.access import password_generation
        from tests.conftest import TINY_SPEC

        store = get_store()
        # an editor signed in under the store's current password; a viewer never signed in
        st.session_state[EDITOR] = password_generation(store.root) if editor else None
        with refusals_shown():
            if which == "launch":
                launching.launch(store, ExperimentSpec.parse({**TINY_SPEC, "name": "new"}))
            elif which == "resume":
                launching.resume(store, 2)
            elif which == "cancel":
                launching.cancel(store, 1)
            elif which == "delete":
                launching.delete(store, 2)
            elif which == "annotate":
                launching.annotate(store, 1, "baseline, wind", "the first try")
            st.success("done")

    at = AppTest.from_function(script, args=(which, editor), default_timeout=60)
    at.run()
    assert not at.exception, [e.value for e in at.exception]
    return at


@pytest.mark.parametrize("which", ["launch", "resume", "cancel", "delete", "annotate"])
def test_every_editing_action_is_refused_for_a_viewer_where_it_acts(team_store, which):
    def state():
        with Store(team_store) as store:
            return [(e["id"], e["status"], e["tags"], e["note"]) for e in store.experiments()]

    before = state()
    at = act(which)
    assert any(f"{which.capitalize()}: this dashboard is read-only" in e for e in errors(at))
    assert state() == before, "a refused action changed the store"
    act(which, editor=True)
    assert state() != before or which == "cancel", "an editor's action goes through"


def test_an_editor_signs_in_and_may_edit(team_store):
    at = page("pages/experiments.py", experiment=2)
    at.text_input(key="access.password").input("wrong password")
    next(b for b in at.button if b.label == "Sign in").click().run()
    assert any("Wrong password" in e for e in errors(at))
    at.text_input(key="access.password").input(PASSWORD)
    next(b for b in at.button if b.label == "Sign in").click().run()
    assert any("Signed in as editor" in c.value for c in at.sidebar.caption)
    assert not next(b for b in at.button if b.label == "Delete…").disabled
    next(b for b in at.button if b.label == "Delete…").click().run()
    at.button(key="experiments.delete_yes").click().run()
    with Store(team_store) as store:
        assert [e["id"] for e in store.experiments()] == [1]


def test_a_real_team_server_is_read_only_in_a_real_browser(team_store, tmp_path):
    log, refused = tmp_path / "server.log", []
    with (
        streamlit_server(ROOT / "app.py", team_store, log, address="0.0.0.0") as url,
        sync_playwright() as p,
    ):
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        tab = browser.new_page(viewport={"width": 1400, "height": 1000})
        tab.goto(f"{url}/setup")
        expect(tab.get_by_text("Read-only: this dashboard is shared")).to_be_visible(timeout=30_000)
        expect(tab.get_by_role("button", name="Launch")).to_be_disabled(timeout=30_000)
        (ROOT / "test-output").mkdir(exist_ok=True)
        tab.screenshot(path=str(ROOT / "test-output" / "team_setup.png"))
        # the probe's case: fresh tabs from loopback (no address) guessing 3 times each, 9 tries in 14 s
        for _tab in range(3):
            fresh = browser.new_context().new_page()  # a new browser context: a new Streamlit session
            fresh.goto(url)
            tries = 0
            while tries < 3:
                fresh.get_by_label("Editor password").fill("wrong password")
                fresh.get_by_role("button", name="Sign in").click()
                wait_until_idle(fresh)  # the last try's message stays on the page until this one's run ends
                said = [fresh.get_by_text(t) for t in ("Wrong password", "Too many wrong", "The server is busy")]
                expect(said[0].or_(said[1]).or_(said[2])).to_be_visible(timeout=30_000)
                if said[2].count():  # at most 2 checks a second server-wide: not a try
                    tab.wait_for_timeout(1000)
                    continue
                tries += 1
                refused.append((_tab, said[1].count() > 0))
                fresh.get_by_label("Editor password").fill("")
        browser.close()
    line = r"failed editor sign-in .* \(session (\S+)\); next try in (\d+) s"
    logged = [(m[1], int(m[2])) for m in re.finditer(line, log.read_text())]
    sessions = list(dict.fromkeys(session for session, _ in logged))
    assert len(sessions) >= 2 and all(not r for t, r in refused if t < 2), (refused, logged)
    # a fresh session's own first two failures cost it nothing: only the shared key can hold the third tab back
    third = [delay for session, delay in logged if session == sessions[2]] if len(sessions) == 3 else []
    held_back = any(r for t, r in refused[6:8] if t == 2) or any(d > 0 for d in third[:2])
    assert held_back, (refused, logged)


def test_a_password_makes_a_loopback_dashboard_a_team_one_and_hides_the_store_path(tmp_path, monkeypatch):
    """A proxy on the same host forwards visitors to a loopback dashboard: a password must still lock it."""
    root = tmp_path / "store"
    with Store(root) as store:
        spec = ExperimentSpec.parse(TINY_SPEC)
        store.create_experiment(spec.to_dict(), spec.spec_hash, status="done")
    monkeypatch.setenv("CURRIGRAPH_STORE", str(root))
    monkeypatch.setenv("CURRIGRAPH_NO_WORKER", "1")
    assert config.get_option("server.address") in (None, "127.0.0.1", "localhost", "")
    open_to_all = page("pages/experiments.py", experiment=1)
    assert not next(b for b in open_to_all.button if b.label == "Delete…").disabled, "no password: as before"
    assert any(str(root) in c.value for c in open_to_all.sidebar.caption)
    set_password(root, PASSWORD)
    at = page("pages/experiments.py", experiment=1)
    assert next(b for b in at.button if b.label == "Delete…").disabled
    assert not any(str(root) in c.value for c in at.sidebar.caption), "a viewer sees no server path"
    monkeypatch.setenv("CURRIGRAPH_TEAM", "1")
    (root / PASSWORD_FILE).unlink()
    asked = page("pages/experiments.py", experiment=1)
    assert next(b for b in asked.button if b.label == "Delete…").disabled, "make run TEAM=1 asks for team mode"


def test_rotating_the_password_signs_a_signed_in_editor_out_at_their_next_action(team_store):
    at = page("pages/experiments.py", experiment=2)
    at.text_input(key="access.password").input(PASSWORD)
    next(b for b in at.button if b.label == "Sign in").click().run()
    assert not next(b for b in at.button if b.label == "Delete…").disabled
    set_password(team_store, "a new password 2")  # engine password, run on the server meanwhile
    at.run()
    assert next(b for b in at.button if b.label == "Delete…").disabled
    assert any("Read-only" in c.value for c in at.sidebar.caption)


def test_wrong_passwords_back_off_twenty_tries_and_the_right_one_waits_too():
    clock = [0.0]
    throttle = Throttle(per_second=1000.0, clock=lambda: clock[0])
    waits = []
    for _ in range(20):
        assert throttle.wait("session:a", "address:x") == 0.0  # each try waits out the last one's delay
        waits.append(throttle.fail("session:a", "address:x"))
        clock[0] += waits[-1]
    assert waits[:2] == [0.0, 0.0] and waits[2:6] == [1.0, 2.0, 4.0, 8.0], waits
    assert all(b >= a for a, b in itertools.pairwise(waits)) and waits[-1] == 300.0, "doubling, up to 5 minutes"
    throttle.fail("session:a", "address:x")  # one more, and no time passes
    assert throttle.wait("session:b", "address:x") == 300.0, "a new session from the same address waits too"
    assert throttle.wait("session:c", "address:y") == 0.0
    throttle.succeed("session:a", "address:x")
    assert throttle.wait("session:a", "address:x") == 0.0
    capped = Throttle(per_second=2.0, clock=lambda: 5.0)
    assert [capped.wait(f"session:{i}") for i in range(3)] == [0.0, 0.0, 1.0], "at most 2 checks a second in all"


def test_a_viewer_that_keeps_guessing_is_told_to_wait(team_store, monkeypatch):
    from dashboard import access

    monkeypatch.setattr(access, "THROTTLE", Throttle(per_second=100.0, clock=lambda: 0.0))  # no time passes
    at = page("pages/experiments.py", experiment=2)
    for _ in range(4):
        at.text_input(key="access.password").input("wrong password")
        next(b for b in at.button if b.label == "Sign in").click().run()
    assert any("Too many wrong passwords: try again in" in e for e in errors(at))
    at.text_input(key="access.password").input(PASSWORD)
    next(b for b in at.button if b.label == "Sign in").click().run()
    assert any("Too many wrong passwords" in e for e in errors(at)), "even the right password waits its turn"


def test_clients_whose_address_is_unknown_share_one_back_off_so_fresh_sessions_are_no_way_round_it():
    # the probe: three fresh tabs from loopback got 9 unthrottled tries in 14 s, each tab its own key
    throttle = Throttle(per_second=1000.0, clock=lambda: 0.0)  # no time passes
    allowed = 0
    for tab in range(3):
        for _ in range(3):
            if throttle.wait(f"session:{tab}", SHARED_KEY) == 0.0:
                allowed += 1
                throttle.fail(f"session:{tab}", SHARED_KEY)
    assert allowed == throttle.shared_free + 1 == 6, allowed
    assert throttle.wait("session:fresh", SHARED_KEY) == 1.0, "a tab opened after them waits with them"
    assert throttle.wait("session:fresh", "address:203.0.113.9") == 0.0, "a known address keeps its own back-off"


def test_x_forwarded_for_is_believed_only_from_a_trusted_proxy():
    proxy = trusted_proxies("127.0.0.1")
    assert client_address("127.0.0.1", "203.0.113.9", proxy) == "203.0.113.9"
    assert client_address("::1", "203.0.113.9", proxy) == "203.0.113.9", "loopback is one peer"
    # a client writes what it likes on the left; the proxy appends the address it saw on the right
    assert client_address("127.0.0.1", "198.51.100.1, 203.0.113.9", proxy) == "203.0.113.9"
    assert client_address("127.0.0.1", "203.0.113.9, not-an-address", proxy) is None
    assert client_address("127.0.0.1", "127.0.0.1", proxy) is None, "only proxies on the way: unknown"
    # untrusted peers cannot pick their own key by sending the header
    assert client_address("10.0.0.7", "203.0.113.9", frozenset()) == "10.0.0.7"
    assert client_address("127.0.0.1", "203.0.113.9", frozenset()) is None
    assert client_address(None, "203.0.113.9", proxy) is None
    with pytest.raises(ValueError, match=r"CURRIGRAPH_TRUSTED_PROXIES: .proxy\.lan. is not an IP address"):
        trusted_proxies("127.0.0.1, proxy.lan")


def test_a_viewer_sees_a_failed_runs_one_line_error_and_no_worker_log(team_store):
    error = 'Traceback (most recent call last):\n  File "/srv/secret/engine/pipeline.py", line 1\nValueError: it broke'
    with Store(team_store) as store:
        store.set_status(2, "failed", error=error)
    (team_store / "worker.log").write_text("started in /srv/secret\n")
    at = page("pages/runs.py", experiment=2)
    shown = " ".join(c.value for c in at.code)
    assert "ValueError: it broke" in shown and "/srv/secret" not in shown and "Traceback" not in shown
    assert not any(e.label.startswith("Worker log") for e in at.expander)
