"""The value rule's runner (``benchmarks/study_tuning.py``) against its protocol and the study it tunes."""

from __future__ import annotations

import re

import pytest

from benchmarks import study_tuning as tuning
from tests.conftest import ROOT


def protocol_candidates() -> dict[str, list[dict[str, list[float]]]]:
    """The candidates table of docs/study-protocol.md, read from its Markdown (``as lunar_lander`` resolved)."""
    text = (ROOT / "docs" / "study-protocol.md").read_text()
    table = text.split("| environment | candidate 1 (the current set) | candidate 2 | candidate 3 |")[1]
    out: dict[str, list] = {}
    for line in table.splitlines()[2:]:
        if not line.startswith("|"):
            break
        name, *cells = [c.strip() for c in line.strip("|").split("|")]
        if all(c.startswith("as ") for c in cells):
            out[name] = out[cells[0][3:]]
            continue
        out[name] = [
            {
                p: [float(v.replace("−", "-")) for v in vals.split("/")]
                for p, vals in re.findall(r"(\w+) ([-−\d./]+)", c)
            }
            for c in cells
        ]
    return out


def test_the_runners_candidates_are_the_ones_the_protocol_wrote():
    """Every environment's three candidates, as docs/study-protocol.md's table writes them, Breakout's included."""
    written = protocol_candidates()
    assert set(written) == set(tuning.CANDIDATES) and "breakout" in written
    for env, candidates in tuning.CANDIDATES.items():
        assert [dict(c) for c in candidates] == written[env], env


@pytest.mark.parametrize("env", ["breakout", "lunar_lander"])
def test_the_runner_tunes_at_the_scale_the_study_runs_at(env):
    """Its experiment is the study's own one, made by ``engine study``'s own parsing of ``--scale ENV=F``: the
    same budget (t × scale, Breakout's ``SCALES`` entry 0.04, everything else 1) and the same spec hash, on the
    study's current values (candidate 1 for both)."""
    import yaml

    from engine.running import study as studies

    study = studies.StudySpec.parse(yaml.safe_load((ROOT / "studies" / "thesis.yaml").read_text()), ROOT)
    scale = tuning.SCALES.get(env, 1.0)
    assert scale == {"breakout": 0.04}.get(env, 1.0)
    planned = studies.expand(study, studies.parse_scales(1.0, {env: scale}, study))
    ours = next(p.spec for p in planned if p.environment == env)
    tuned = tuning.spec_of(env, tuning.CANDIDATES[env][0])
    assert tuned.curriculum.total_timesteps == round(study.environments[env].t * scale)
    assert tuned.spec_hash == ours.spec_hash


def test_the_committed_evidence_is_what_the_committed_record_says_and_the_rest_is_not_settled():
    """docs/study-protocol-tuning.md, rebuilt from benchmarks/results/study_tuning_runs.json alone (no training;
    pendulum's controller test is measured again), is the committed page apart from the commit it names: so the
    page and the record agree, and ``--write`` can keep every settled environment without naming it. Every
    environment the page leaves out (Breakout, while its tuning runs) is one the record does not settle: asking for
    it without training raises, naming the seeds it lacks."""
    committed = tuning.OUT.read_text()
    shown = re.findall(r"^## (\w+) \(T = ", committed, flags=re.M)
    assert shown and set(shown) <= set(tuning.CANDIDATES)
    rebuilt = tuning.markdown([tuning.tuning(env, 1, train=False) for env in shown], "COMMIT")
    written_at = re.search(r"--write` at (\w+)\.", committed).group(1)
    assert rebuilt.replace("COMMIT", written_at) == committed
    for env in set(tuning.CANDIDATES) - set(shown):
        with pytest.raises(tuning.NotRecorded, match=rf"{env}/\d/\w+: seeds \[.*\] are not in"):
            tuning.tuning(env, 1, train=False)
