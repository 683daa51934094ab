"""The Graph page."""

import streamlit as st

st.title("Graph")
st.info("Not built yet.")
