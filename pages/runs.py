"""The Runs page."""

import streamlit as st

st.title("Runs")
st.info("Not built yet.")
