"""The Report page."""

import streamlit as st

st.title("Report")
st.info("Not built yet.")
