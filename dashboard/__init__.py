"""Shared pieces of the Streamlit dashboard (the pages live in ``pages/``)."""
