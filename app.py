"""Currigraph's dashboard: the router and the shared sidebar.

``make run`` starts it at http://localhost:8501 on the store in ``CURRIGRAPH_STORE``
(default ``./runs``). The dashboard never trains: it queues experiments in the store and
starts a background worker (``python -m engine worker``) that outlives it.
"""

from __future__ import annotations

from pathlib import Path

import streamlit as st

from dashboard.access import can_edit, sign_in, sign_out, team_mode
from dashboard.common import carried_query, get_store, routed

# The icon is a file this server serves: a named icon or an emoji favicon is fetched from an outside host.
st.set_page_config(
    page_title="Currigraph", page_icon=str(Path(__file__).parent / "dashboard" / "favicon.png"), layout="wide"
)

PAGES = [
    st.Page("pages/experiments.py", title="Experiments", icon=":material/science:", default=True),
    st.Page("pages/setup.py", title="Setup", icon=":material/tune:"),
    st.Page("pages/runs.py", title="Runs", icon=":material/monitoring:"),
    st.Page("pages/ordering.py", title="Ordering", icon=":material/sort:"),
    st.Page("pages/graph.py", title="Graph", icon=":material/account_tree:"),
    st.Page("pages/curves.py", title="Curves", icon=":material/show_chart:"),
    st.Page("pages/report.py", title="Report", icon=":material/description:"),
    st.Page("pages/compare.py", title="Compare", icon=":material/compare_arrows:"),
    st.Page("pages/study.py", title="Study", icon=":material/table_chart:"),
]

# the sidebar's links are drawn here, not by st.navigation: each carries the experiment and seed in view,
# so a page change keeps them in the URL from its first run (a query set during that run would be dropped)
page = st.navigation(PAGES, position="hidden")
with st.sidebar:
    links = st.container()
    st.divider()
    if can_edit():  # viewers see no server paths
        st.caption(f"Store: `{get_store().root}`")
    if team_mode():
        if can_edit():
            st.caption(":material/edit: Signed in as editor.")
            st.button("Sign out", on_click=sign_out, key="access.sign_out")
        else:
            st.caption(":material/lock: Read-only: this dashboard is shared. Editors sign in to change anything.")
            with st.form("access.sign_in", border=False):
                password = st.text_input("Editor password", type="password", key="access.password")
                if st.form_submit_button("Sign in"):
                    refused = sign_in(get_store().root, password)
                    if refused is None:
                        st.rerun()
                    st.error(refused)
try:
    with routed():
        page.run()
finally:  # after the page, which may have changed what is in view (and even when it stopped early)
    with links:
        for each in PAGES:
            st.page_link(each, query_params=carried_query(), width="stretch")
