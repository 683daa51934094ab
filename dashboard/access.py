"""Who may edit: everyone on a loopback dashboard; on a team dashboard, only a session signed in as editor.

A dashboard is a team dashboard when its store has an editor password (``engine password``),
when it is asked to be one (``make run TEAM=1``, which sets ``CURRIGRAPH_TEAM=1``), or when it
serves beyond loopback (``make run ADDRESS=0.0.0.0``). So a proxy on the same host, forwarding
to a loopback dashboard, hands its visitors no editor rights once a password is set. Viewers
read every page, view link and export; Launch, Cancel, Resume and Delete are refused. The
refusal is made here, in the functions that act (``dashboard.launching`` calls
``require_editor`` first), not only by the pages hiding their buttons. A signed-in session
edits only while the password it signed in with is the store's: rotating it signs every editor
out at their next action. Wrong passwords back off (``engine.store.access.Throttle``), per session and
per client address, and are logged with their time and address. Clients whose address is unknown
(loopback, or behind a proxy that ``CURRIGRAPH_TRUSTED_PROXIES`` does not name) share one back-off.
"""

from __future__ import annotations

import hmac
import logging
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager

import streamlit as st

from engine.store.access import (
    SHARED_KEY,
    Throttle,
    check_password,
    client_address,
    has_password,
    password_generation,
    trusted_proxies,
)

__all__ = [
    "LOOPBACK",
    "READ_ONLY_HELP",
    "ReadOnly",
    "can_edit",
    "refusals_shown",
    "require_editor",
    "sign_in",
    "sign_out",
    "team_mode",
    "viewer_note",
]

LOOPBACK = ("127.0.0.1", "localhost", "::1")
"""The addresses that only this machine can reach."""
EDITOR = "access.editor"
"""The session key that holds the password generation a session signed in under (absent: a viewer)."""
TEAM_ENV = "CURRIGRAPH_TEAM"
"""``1`` makes the dashboard a team dashboard whatever its address (``make run TEAM=1``)."""
THROTTLE = Throttle()
"""One back-off for the whole server: its sessions run in threads of one process."""
LOG = logging.getLogger("currigraph.access")
READ_ONLY_HELP = "Read-only: this dashboard is shared; sign in as editor in the sidebar to change anything."


class ReadOnly(PermissionError):
    """An editing action asked for by a viewer of a team dashboard."""


def _store_root():
    from dashboard.common import get_store  # imported here: common's pages import this module

    return get_store().root


def team_mode() -> bool:
    """Whether viewers are read-only: the store has an editor password, it was asked for, or it serves off loopback."""
    if os.environ.get(TEAM_ENV) == "1" or has_password(_store_root()):
        return True
    return str(st.get_option("server.address") or "0.0.0.0") not in LOOPBACK


def can_edit() -> bool:
    """Whether this session may launch, cancel, resume and delete: signed in under the store's current password."""
    if not team_mode():
        return True
    signed = st.session_state.get(EDITOR)
    current = password_generation(_store_root())  # None: no password, so nobody is signed in
    return isinstance(signed, str) and current is not None and hmac.compare_digest(signed, current)


def viewer_note(what: str, where: object = None) -> None:
    """For a viewer, one line beside greyed-out controls: what an editor can do there, and how to become one."""
    if not can_edit():
        (where or st).caption(f":material/lock: An editor can {what} here; sign in as editor in the sidebar.")


def require_editor(action: str) -> None:
    """Refuse ``action`` unless this session may edit.

    Raises
    ------
    ReadOnly
        Naming the action, on a team dashboard for a session that has not signed in.
    """
    if not can_edit():
        raise ReadOnly(f"{action}: this dashboard is read-only for viewers; sign in as editor in the sidebar")


def _client() -> tuple[str, str | None]:
    """This session's id and its client's address (None where it cannot be told apart from others).

    Streamlit gives no address for loopback, so a loopback connection with a request behind it is
    127.0.0.1 here; ``engine.store.access.client_address`` then believes ``X-Forwarded-For`` only
    from a trusted proxy.
    """
    from streamlit.runtime.scriptrunner_utils.script_run_context import get_script_run_ctx

    ctx = get_script_run_ctx(suppress_warning=True)
    try:
        peer, headers = st.context.ip_address, st.context.headers
        forwarded = headers.get("X-Forwarded-For") if headers else None
        if peer is None and headers:
            peer = "127.0.0.1"
    except Exception:  # AppTest and bare script runs have no request to read it from
        peer, forwarded = None, None
    return (ctx.session_id if ctx else "no session"), client_address(peer, forwarded, trusted_proxies())


def sign_in(store_root, password: str) -> str | None:
    """Sign this session in as editor if ``password`` is the store's; None, or why not.

    A session or address that has failed too often must wait first (``THROTTLE``), and every
    failure is logged with its time and address.
    """
    try:
        session, address = _client()
    except ValueError as err:  # CURRIGRAPH_TRUSTED_PROXIES names something that is not an address
        return str(err)
    # every unknown address is one shared key, with a few more free tries: fresh tabs are no way round it
    keys = (f"session:{session}", f"address:{address}" if address else SHARED_KEY)
    wait, busy = THROTTLE.waits(*keys)
    if wait > 0:
        return f"Too many wrong passwords: try again in {wait:.0f} s."
    if busy > 0:
        return f"The server is busy checking sign-ins: try again in {busy:.0f} s."
    token = password_generation(store_root)
    if token is not None and check_password(store_root, password):
        THROTTLE.succeed(*keys)
        st.session_state[EDITOR] = token
        return None
    delay = THROTTLE.fail(*keys)
    st.session_state.pop(EDITOR, None)
    LOG.warning(
        "failed editor sign-in at %s from %s (session %s); next try in %.0f s",
        time.strftime("%Y-%m-%d %H:%M:%S"),
        address or "an unknown address",
        session,
        delay,
    )
    return "Wrong password, or none is set (python -m engine password)."


def sign_out() -> None:
    """Back to a viewer's read-only session."""
    st.session_state.pop(EDITOR, None)


@contextmanager
def refusals_shown() -> Iterator[None]:
    """Show a refused editing action as an error on the page instead of a traceback."""
    try:
        yield
    except ReadOnly as err:
        st.error(str(err), icon=":material/lock:")
