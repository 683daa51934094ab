"""The render benchmark's pure parts: its laps, its goals and table, its docs section, its command line.

The browser measurements themselves run only in ``python -m benchmarks.render_bench``.
"""

from __future__ import annotations

import doctest
import json
import math

import pytest

from benchmarks import render_bench as rb


def result(rows: list[dict]) -> dict:
    """A result as ``run_benchmark`` returns it, with only what the table reads."""
    return {"measurements": rows}


FLOORS = [
    {"page": "empty page", "combinations": None, "first": [0.5, 0.7, 0.6]},
    {"page": "page floor", "combinations": None, "first": [2.0, 1.9, 2.1], "change": [0.4, 0.5, 0.3]},
    {"page": "graph floor", "combinations": None, "first": [2.5, 2.4, 2.6], "change": [0.9, 1.0, 1.1]},
]


def test_the_doctests_hold():
    assert doctest.testmod(rb).failed == 0


def test_a_lap_goes_through_the_pages_in_the_sidebars_order_and_ends_where_it_began():
    lap = rb.dashboard_lap(["study", "ordering", "experiments"], 256)
    assert [s.path for s in lap] == ["", "ordering", "study"]
    assert [s.row for s in lap] == [("experiments", 256), ("ordering", 256), ("study", 256)]
    assert all(s.nodes == 0 for s in lap)


def test_a_single_page_is_reached_from_the_one_above_it_in_the_sidebar():
    lap = rb.dashboard_lap(["graph"], 81)
    assert [(s.page, s.path, s.nodes, s.row) for s in lap] == [
        ("ordering", "ordering", 0, None),
        ("graph", "graph", 81, ("graph", 81)),
    ]
    lap = rb.dashboard_lap(["experiments"])  # the first page: from the last one, as the sidebar wraps round a lap
    assert [(s.path, s.row) for s in lap] == [("study", None), ("", ("experiments", 256))]


def test_every_dashboard_page_has_a_readiness_probe_and_the_floor_lap_measures_both_floors():
    assert set(rb.DASHBOARD) <= set(rb.PAGES)
    assert {s.row for s in rb.FLOOR_LAP} == {("page floor", None), ("graph floor", None), None}
    assert rb.FLOOR_LAP[-1].path == "", "the floor lap ends on the floor app's default page, where it opens"


@pytest.mark.parametrize("pages", [[], ["graph", "nope"]])
def test_a_lap_of_unknown_or_no_pages_is_refused(pages):
    with pytest.raises(ValueError, match="pages"):
        rb.dashboard_lap(pages)


def test_the_probe_is_filled_in_and_an_unknown_page_is_refused():
    script = rb.probe_script(rb.want("graph", 81, "graph"))
    assert "WANT" not in script
    assert json.dumps({"kind": "graph", "nodes": 81, "path": "graph", "graph": True}) in script
    with pytest.raises(ValueError, match="'nope'"):
        rb.want("nope")


def test_the_goals_compare_each_page_with_its_own_floor():
    rows = [
        # first: median 2.5 = 1.25x the page floor's 2.0 (met); change: median 0.7 = 1.75x its 0.4 (missed)
        {"page": "curves", "combinations": 256, "first": [2.4, 2.5, 2.6], "change": [0.6, 0.7, 0.8]},
        # against the graph floor: first 3.5 / 2.5 = 1.4x (missed); change 1.2 / 1.0 (met)
        {"page": "graph", "combinations": 81, "first": [3.4, 3.5, 3.6], "change": [1.2, 1.1, 1.3]},
        # a failed page change misses its goal whatever the others read
        {"page": "runs", "combinations": 256, "first": [2.0, 2.0, 2.0], "change": [0.4, None, 0.4]},
    ]
    judged = {(v["page"], v["combinations"], v["way"]): v for v in rb.verdicts(result(FLOORS + rows))}
    assert set(judged) == {(r["page"], r["combinations"], way) for r in rows for way in ("first", "change")}
    assert judged["curves", 256, "first"]["ratio"] == pytest.approx(1.25)
    assert judged["curves", 256, "first"]["met"]
    assert judged["curves", 256, "change"]["ratio"] == pytest.approx(1.75)
    assert not judged["curves", 256, "change"]["met"]
    assert judged["graph", 81, "first"]["floor"] == "graph floor"
    assert judged["graph", 81, "first"]["ratio"] == pytest.approx(1.4)
    assert not judged["graph", 81, "first"]["met"]
    assert judged["graph", 81, "change"]["ratio"] == pytest.approx(1.2)
    assert judged["graph", 81, "change"]["met"]
    assert judged["runs", 256, "change"]["failed"] == 1
    assert not judged["runs", 256, "change"]["met"]
    line = rb.summary(result(FLOORS + rows))
    assert line.startswith("Goals met: 3 of 6.")
    assert "curves 256 page change (1.75× > 1.5×)" in line
    assert "runs 256 page change (1 failed)" in line


def test_the_table_has_a_row_per_measurement_and_marks_what_failed():
    rows = [{"page": "study", "combinations": 256, "first": [None, None], "change": [0.5, 0.6]}]
    text = rb.table(result(FLOORS + rows))
    lines = text.splitlines()
    assert len(lines) == 2 + len(FLOORS) + len(rows)
    assert lines[2].startswith("| empty page |  |  | 0.60 s | 0.70 s |")
    assert "— (2 failed)" in lines[-1]
    assert "**missed**" in lines[-1]
    assert "1.38×" in lines[-1], "0.55 s against the page floor's 0.4 s"
    assert all(line.count("|") == lines[0].count("|") for line in lines)
    assert math.isnan(rb.verdicts(result(FLOORS + rows))[0]["ratio"])


def test_a_section_is_replaced_in_place_and_the_others_are_kept(tmp_path):
    path = tmp_path / "benchmarks.md"
    path.write_text("# Benchmarks\n\n## One\n\nold one\n\n## Dashboard render times\n\nold\n\n## Two\n\ntwo\n")
    rb.replace_section(path, rb.SECTION, f"{rb.SECTION}\n\nnew\n")
    assert (
        path.read_text() == "# Benchmarks\n\n## One\n\nold one\n\n## Dashboard render times\n\nnew\n\n## Two\n\ntwo\n"
    )
    rb.replace_section(path, "## Three", "## Three\n\nthree\n")
    assert path.read_text().endswith("## Two\n\ntwo\n\n## Three\n\nthree\n")
    # a benchmark's record: its command, then each part a paragraph, and a blank line before the next heading
    rb.write_section(path, "## One", "benchmarks.x", ["--a", "b c"], "protocol", "| table |")
    python = rb.command_line("benchmarks.x", []).split(" -m ")[0]
    assert f"## One\n\n```\n{python} -m benchmarks.x --a 'b c'\n```\n\nprotocol\n\n| table |\n\n## Dashboard" in (
        path.read_text()
    )


@pytest.mark.parametrize("argv", [["--pages", "graph,nope"], ["--pages", ","], ["--repeat", "0"]])
def test_the_command_line_refuses_what_it_cannot_measure(argv, capsys):
    with pytest.raises(SystemExit) as raised:
        rb.main(argv)
    assert raised.value.code == 2
    assert "not allowed" in capsys.readouterr().err


def test_the_render_profiles_pure_parts_hold(tmp_path):
    """The profile's doctests; each part page reached from page A; its apps' scripts compile once filled in;
    its wrapper logs a script run's start and end around the script's own work."""
    import subprocess
    import sys

    from benchmarks import render_profile as rp

    assert doctest.testmod(rp).failed == 0
    lap = rp.parts_lap()
    assert [s.path for s in lap[1::2]] == [""] * len(rp.PARTS) and all(s.row is None for s in lap[1::2])
    assert [s.row[0] for s in lap[::2]] == [name for name, _ in rp.PARTS.values()]
    compile(rp.PARTS_APP.replace("GRAPH_FILE", "'x'").replace("PARTS_SPEC", "{}"), "parts_app.py", "exec")
    script, log = tmp_path / "slow.py", tmp_path / "runs.log"
    script.write_text("import time\nopen(__file__ + '.at', 'w').write(repr(time.time()))\ntime.sleep(0.2)\n")
    timed = rp.TIMED.replace("__RUNS_LOG__", repr(str(log))).replace("__APP__", repr(str(script)))
    (tmp_path / "timed.py").write_text(timed)
    subprocess.run([sys.executable, str(tmp_path / "timed.py")], check=True)
    ((began, ended),) = rp.script_runs(log)
    inside = float((tmp_path / "slow.py.at").read_text())
    assert began <= inside <= ended and ended - began >= 0.2
    nan = {"ready": float("nan")}
    assert "| nan s |" in rp.table({"rows": [{"page": "p", "combinations": 256, "readings": [nan]}]})
