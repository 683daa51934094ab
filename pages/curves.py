"""The Curves page."""

import streamlit as st

st.title("Curves")
st.info("Not built yet.")
