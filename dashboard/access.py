"""Who may edit: everyone on a loopback dashboard; on a team dashboard, only a session signed in as editor.

A dashboard served beyond loopback (``make run ADDRESS=0.0.0.0``) is read-only for its
viewers: every page, view link and export works, and Launch, Cancel, Resume and Delete
are refused. The refusal is made here, in the functions that act (``dashboard.launching``
calls ``require_editor`` first), not only by the pages hiding their buttons.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import streamlit as st

from engine.access import check_password, has_password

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
]

LOOPBACK = ("127.0.0.1", "localhost", "::1")
"""The addresses that only this machine can reach."""
EDITOR = "access.editor"
"""The session key that marks a session signed in as editor."""
READ_ONLY_HELP = "Read-only: this dashboard is shared; sign in as editor in the sidebar to change anything."


class ReadOnly(PermissionError):
    """An editing action asked for by a viewer of a team dashboard."""


def team_mode() -> bool:
    """Whether the dashboard serves beyond loopback, so that viewers are read-only."""
    return str(st.get_option("server.address") or "0.0.0.0") not in LOOPBACK


def can_edit() -> bool:
    """Whether this session may launch, cancel, resume and delete."""
    return not team_mode() or bool(st.session_state.get(EDITOR))


def require_editor(action: str) -> None:
    """Refuse ``action`` unless this session may edit.

    Raises
    ------
    ReadOnly
        Naming the action, on a team dashboard for a session that has not signed in.
    """
    if not can_edit():
        raise ReadOnly(f"{action}: this dashboard is read-only for viewers; sign in as editor in the sidebar")


def sign_in(store_root, password: str) -> bool:
    """Sign this session in as editor if ``password`` is the store's editor password."""
    ok = has_password(store_root) and check_password(store_root, password)
    st.session_state[EDITOR] = ok
    return ok


def sign_out() -> None:
    """Back to a viewer's read-only session."""
    st.session_state[EDITOR] = False


@contextmanager
def refusals_shown() -> Iterator[None]:
    """Show a refused editing action as an error on the page instead of a traceback."""
    try:
        yield
    except ReadOnly as err:
        st.error(str(err), icon=":material/lock:")
