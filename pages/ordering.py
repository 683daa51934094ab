"""The Ordering page."""

import streamlit as st

st.title("Ordering")
st.info("Not built yet.")
