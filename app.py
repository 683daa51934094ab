"""Currigraph's dashboard: the experiments in the store.

Reads the store named by ``CURRIGRAPH_STORE`` (default ``./runs``); never trains.
"""

from __future__ import annotations

import time

import pandas as pd
import streamlit as st

from engine.store import Store, default_store_dir

st.set_page_config(page_title="Currigraph", layout="wide")


@st.cache_resource
def store_handle(root: str) -> Store:
    return Store(root)


store = store_handle(str(default_store_dir()))
st.title("Currigraph")
st.caption(f"Store: `{store.root}`")
rows = [
    {
        "id": e["id"],
        "name": e["name"],
        "environment": e["spec"]["environment"],
        "parameters": ", ".join(f"{k} {v}" for k, v in e["spec"]["parameters"].items()),
        "status": e["status"],
        "created": time.strftime("%Y-%m-%d %H:%M", time.localtime(e["created"])),
        "improvement": (e["summary"] or {}).get("improvement", {}).get("mean"),
    }
    for e in store.experiments()
]
if rows:
    st.dataframe(pd.DataFrame(rows), hide_index=True, width="stretch")
else:
    st.info("No experiments yet. Run one with `python -m engine run SPEC.yaml`.")
