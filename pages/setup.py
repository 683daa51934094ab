"""The Setup page."""

import streamlit as st

st.title("Setup")
st.info("Not built yet.")
