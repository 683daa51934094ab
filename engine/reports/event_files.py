"""An experiment's curves as TensorBoard event files, to open in the tool a team already uses.

``python -m engine export EXP_ID --tensorboard DIR`` writes one TensorBoard run per stored
training run: ``seed<S>/curriculum``, ``seed<S>/vanilla``, ``seed<S>/vanilla_design_cost``
and ``seed<S>/grid/<combination>``. Each holds ``episode/return`` at every finished
episode's step (the curves the store holds, nothing recomputed), the training metrics under
SB3's own logger tags (``train/value_loss``, ``train/approx_kl``, ``time/fps``…) at the step of
each update and, for a curriculum run, ``curriculum/phase`` at each phase's first step. Written
with ``torch.utils.tensorboard``. (SB3's own TensorBoard output writes an update's values at its
next dump, one rollout later; here they sit at the step the update was made.)
"""

from __future__ import annotations

from pathlib import Path

from engine.spec.keys import grid_keys
from engine.spec.model import ExperimentSpec
from engine.store.database import Store

__all__ = ["write_event_files"]


def write_event_files(store: Store, experiment_id: int, folder: str | Path) -> list[str]:
    """Write every run of ``experiment_id`` under ``folder``; return the run folders written, relative to it."""
    from torch.utils.tensorboard import SummaryWriter

    spec = ExperimentSpec.parse(store.experiment(experiment_id)["spec"])
    folder = Path(folder)
    runs: dict[str, tuple[list, list[int], list[dict]]] = {}
    for (seed, kind), run in sorted(store.runs(experiment_id).items()):
        runs[f"seed{seed}/{kind}"] = (run["curve"], run.get("phase_starts", []), run.get("metrics") or [])
    keys = grid_keys(spec, held=store.training_keys)
    trainings = store.trainings(keys.values())
    for (seed, combo), key in keys.items():
        if key in trainings:
            name = ",".join(f"{n}={v:g}" for n, v in zip(spec.names, combo, strict=True))
            runs[f"seed{seed}/grid/{name}"] = (trainings[key]["curve"], [], trainings[key]["metrics"])
    for name, (curve, phase_starts, metrics) in runs.items():
        with SummaryWriter(log_dir=str(folder / name)) as writer:
            for step, reward in curve:
                writer.add_scalar("episode/return", reward, global_step=int(step))
            for row in metrics:
                for tag, value in row.items():
                    if tag != "step":
                        writer.add_scalar(tag, value, global_step=int(row["step"]))
            for phase, step in enumerate(phase_starts):
                writer.add_scalar("curriculum/phase", phase, global_step=int(step))
    return list(runs)
