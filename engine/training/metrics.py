"""The training metrics a training keeps beside its curve: SB3's logger tags and their names for people.

A training records one row per update (``training.TrainingMetrics`` for SB3, ``batched._metric_rows``
for the batched trainer): ``step``, the env step of the update, and a value per tag. No torch here, so
the dashboard and the export read them without loading a trainer.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

__all__ = ["CLOCK_TAGS", "ELAPSED", "METRIC_TAGS", "RETURN", "metric_label", "metric_series", "metric_tags"]

RETURN = "episode/return"
"""The curve's own tag: the return of every finished episode."""
ELAPSED = "time/time_elapsed"
"""Wall-clock seconds since the training began, at each update (SB3's logger tag for the same figure): what
the curves' wall-clock axis is read from."""
CLOCK_TAGS = ("time/fps", ELAPSED)
"""The tags the wall clock sets: the same spec and seed give the same numbers in every other tag."""
METRIC_TAGS = {
    "train/policy_gradient_loss": "policy loss",
    "train/value_loss": "value loss",
    "train/entropy_loss": "entropy loss",
    "train/approx_kl": "approx KL",
    "train/clip_fraction": "clip fraction",
    "train/explained_variance": "explained variance",
    "train/loss": "loss",
    "train/std": "action std",
    "time/fps": "env steps per second",
    ELAPSED: "seconds of training",
}
"""A PPO update's metrics, by SB3's own logger tag, in the order a picker lists them. Other algorithms'
``train/*`` tags (SAC's ``train/actor_loss``…) are kept as SB3 logs them and listed after these."""


def metric_label(tag: str) -> str:
    """``value loss (train/value_loss)``: a tag as a picker and an axis name it."""
    if tag == RETURN:
        return "training reward (episode return)"
    name = METRIC_TAGS.get(tag)
    return f"{name} ({tag})" if name else tag


def metric_tags(rows: Iterable[Iterable[Mapping[str, float]]]) -> list[str]:
    """Every tag that some training's metric rows hold: ``METRIC_TAGS``' first, in its order, then the rest sorted."""
    found = {tag for run in rows for row in run for tag in row if tag != "step"}
    return [t for t in METRIC_TAGS if t in found] + sorted(found - set(METRIC_TAGS))


def metric_series(run: Mapping, tag: str) -> list[list[float]]:
    """A run's (or grid training's) ``[[step, value], ...]`` of ``tag``: its curve for ``RETURN``."""
    if tag == RETURN:
        return run.get("curve") or []
    return [[row["step"], row[tag]] for row in run.get("metrics") or [] if tag in row]
