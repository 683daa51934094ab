"""The Experiments page."""

import streamlit as st

st.title("Experiments")
st.info("Not built yet.")
