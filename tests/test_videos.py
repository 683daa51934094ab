"""Rollout clips: recorded when the spec asks, stored, shown on Curves; a note where nothing renders."""

from __future__ import annotations

import io

import pytest
from PIL import Image

from engine.method.comparison import RUN_KINDS
from engine.store import Store
from engine.training.videos import FPS, MAX_SIDE, SECONDS, VideoUnavailable, clip_name, record
from tests.conftest import ROOT, TINY_SPEC, run_here, write_spec
from tests.test_dashboard_views import open_page

# Its experiment with clips is trained once, not once per xdist worker.
pytestmark = pytest.mark.xdist_group("test_videos")


@pytest.fixture(scope="module")
def with_clips(tmp_path_factory):
    folder = tmp_path_factory.mktemp("clips")
    spec = {**TINY_SPEC, "name": "tiny pendulum with clips", "videos": True, "seeds": [0]}
    run_here("run", str(write_spec(folder, spec)), "--store", str(folder / "store"), "--workers", "1")
    return folder / "store"


def test_a_run_that_asks_for_videos_keeps_a_clip_of_every_run(with_clips):
    with Store(with_clips) as store:
        summary = store.experiment(1)["summary"]
        for kind in RUN_KINDS:
            data = store.video(clip_name(1, 0, kind))
            assert data is not None and data.startswith(b"GIF8"), kind
            gif = Image.open(io.BytesIO(data))
            assert gif.n_frames > 1 and max(gif.size) <= MAX_SIDE
            assert len(data) < 1_000_000, "a clip stays small enough to embed"
    assert summary["video_notes"] == []
    from engine.spec import ExperimentSpec
    from engine.spec.keys import grid_keys
    from engine.training.videos import grid_clip_name

    with Store(with_clips) as store:
        keys = grid_keys(ExperimentSpec.parse(store.experiment(1)["spec"])).values()
        assert all(store.video(grid_clip_name(k)).startswith(b"GIF8") for k in keys), "every grid model's clip too"


def test_a_clip_is_the_agent_acting_from_the_evaluation_seed(with_clips):
    from stable_baselines3 import PPO

    with Store(with_clips) as store:
        run = store.runs(1)[(0, "curriculum")]
        model = PPO.load(io.BytesIO(store.read_run_model(run)), device="cpu")
        stored = store.video(clip_name(1, 0, "curriculum"))
    target = run["phases"][-1]
    again = record(model, "pendulum", target, seed=100)
    assert again == stored, "the same agent from the same seed gives the same clip"
    other = record(model, "pendulum", target, seed=101)
    assert other != stored
    assert Image.open(io.BytesIO(again)).info["duration"] == round(1000 / FPS)
    assert SECONDS * FPS >= Image.open(io.BytesIO(again)).n_frames > 1


def test_an_environment_that_cannot_render_gets_a_note_not_a_failure(monkeypatch):
    from engine.inputs import CUSTOM_PREFIX

    monkeypatch.syspath_prepend(str(ROOT / "tests" / "fixtures" / "testpkg"))
    corridor = CUSTOM_PREFIX + (
        '{"gym_id":"currigraph_testpkg:Corridor-v0","kwargs":{},"max_episode_steps":null,"parameters":'
        '{"config.length":{"default":6,"description":"","high":40,"integer":true,"low":2}},'
        '"policy":"MlpPolicy","wrappers":[]}'
    )
    with pytest.raises(VideoUnavailable, match="cannot render frames here"):
        record(None, corridor, {"config.length": 4}, seed=0)


def test_curves_shows_the_clips_side_by_side(monkeypatch, with_clips):
    at = open_page(monkeypatch, with_clips, "pages/curves.py")
    images = at.get("image")
    assert len(images) == 3, "curriculum, vanilla (same t), vanilla (t + design cost)"
    assert any("What the agents do" in s.value for s in at.subheader)


def test_an_editor_records_clips_on_demand_from_curves(monkeypatch, finished_store, tmp_path):
    import shutil

    store = tmp_path / "store"
    shutil.copytree(finished_store, store)  # runs that kept their models, and no clip yet
    at = open_page(monkeypatch, store, "pages/curves.py", timeout=180, seed=1)
    assert not at.get("image")
    at.button(key="curves_record").click().run()
    assert not at.exception, [e.value for e in at.exception]
    assert len(at.get("image")) == 3
    with Store(store) as s:
        assert all(s.video(clip_name(1, 1, kind)) for kind in RUN_KINDS)
        assert not any(s.video(clip_name(1, 0, kind)) for kind in RUN_KINDS), "only the seed in view"


def test_the_offline_report_embeds_the_seeds_clips_within_its_budget(with_clips):
    import base64
    import re

    from dashboard.export import CLIP_BUDGET, report_html
    from engine.reports.experiment import experiment_report

    with Store(with_clips) as store:
        rep = experiment_report(store, 1)
        clips = {kind: store.video(clip_name(1, 0, kind)) for kind in RUN_KINDS}
    doc = report_html(rep, 0, clips)
    embedded = [base64.b64decode(m) for m in re.findall(r'src="data:image/gif;base64,([^"]+)"', doc)]
    assert embedded == list(clips.values()), "each clip, byte for byte, in order"
    # Over the budget, the clips that do not fit are named instead of embedded.
    big = {"a": b"GIF89a" + b"x" * (CLIP_BUDGET - 10), "b": clips["curriculum"]}
    doc = report_html(rep, 0, big)
    assert doc.count("data:image/gif;base64,") == 1 and "Left out to keep the file small: b." in doc


def test_graph_shows_a_nodes_agent_once_an_editor_records_it(monkeypatch, finished_store, tmp_path):
    import shutil

    from engine.spec import ExperimentSpec
    from engine.spec.keys import training_key
    from engine.training.videos import grid_clip_name

    store = tmp_path / "store"
    shutil.copytree(finished_store, store)
    at = open_page(monkeypatch, store, "pages/graph.py", timeout=180, seed=1)
    box = at.selectbox(key="graph_clip_node")
    box.set_value("g=14, m=1").run()
    at.button(key="graph_record").click().run()
    assert not at.exception, [e.value for e in at.exception]
    assert len(at.get("image")) == 1
    with Store(store) as s:
        spec = ExperimentSpec.parse(s.experiment(1)["spec"])
        key = training_key(spec, {"g": 14.0, "m": 1.0}, 1)
        assert s.video(grid_clip_name(key)).startswith(b"GIF8"), "the clip of seed 1's model of (g=14, m=1)"
