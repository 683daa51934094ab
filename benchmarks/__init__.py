"""Benchmarks: scripts that print figures and ratios measured side by side in one run.

``python -m benchmarks.bench`` (throughput), ``python -m benchmarks.savings`` (what the
cheaper-design options save) and ``python -m benchmarks.render_bench`` (page speed in a
real browser). None of this is product code; nothing in ``engine/`` or ``dashboard/``
imports it.
"""
