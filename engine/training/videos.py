"""Rollout videos: a few seconds of an agent acting, as an animated GIF, to see what the numbers mean.

Recorded with the environment's ``render_mode="rgb_array"`` and deterministic actions, from
an evaluation seed, and written with Pillow (no video codec to install). Every frame is scaled
so its longer side is at most ``MAX_SIDE`` pixels, which keeps a clip to a few hundred kB.
An environment that cannot render, or a machine without what it needs to, raises
``VideoUnavailable`` with the reason, for the caller to show as a note.
"""

from __future__ import annotations

import io
from collections.abc import Mapping

import numpy as np

from engine.errors import CurrigraphError

__all__ = [
    "FPS",
    "MAX_SIDE",
    "SECONDS",
    "VideoUnavailable",
    "clip_name",
    "grid_clip_name",
    "record",
    "record_grid",
    "record_grid_models",
    "record_runs",
]

SECONDS = 6
FPS = 20
MAX_SIDE = 240


class VideoUnavailable(CurrigraphError):
    """The environment could not be rendered here; the message says why."""


def record(
    model, environment: str, combination: Mapping[str, float], *, seed: int, seconds: int = SECONDS, fps: int = FPS
) -> bytes:
    """``seconds × fps`` steps of ``model`` acting deterministically on ``combination``, as GIF bytes.

    The clip starts from ``env.reset(seed=seed)`` and restarts the episode when one ends.

    Raises
    ------
    VideoUnavailable
        If the environment cannot be built with ``render_mode="rgb_array"`` or renders no frame.
    """
    from PIL import Image

    from engine.envs import get_family

    try:
        env = get_family(environment).make(dict(combination), render_mode="rgb_array")
    except Exception as err:  # an environment without rgb_array rendering, or no display libraries here
        raise VideoUnavailable(f"{environment} cannot render frames here: {type(err).__name__}: {err}") from err
    frames = []
    try:
        obs, _ = env.reset(seed=seed)
        for _ in range(seconds * fps):
            frame = env.render()
            if frame is None or np.asarray(frame).ndim != 3:
                raise VideoUnavailable(f"{environment} renders no rgb_array frame")
            frames.append(_small(Image.fromarray(np.asarray(frame, dtype=np.uint8))))
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                obs, _ = env.reset()
    except VideoUnavailable:
        raise
    except Exception as err:
        raise VideoUnavailable(f"{environment} failed while rendering: {type(err).__name__}: {err}") from err
    finally:
        env.close()
    out = io.BytesIO()
    frames[0].save(out, format="GIF", save_all=True, append_images=frames[1:], duration=round(1000 / fps), loop=0)
    return out.getvalue()


def _small(image):
    scale = MAX_SIDE / max(image.size)
    if scale < 1:
        image = image.resize((max(1, round(image.width * scale)), max(1, round(image.height * scale))))
    return image.convert("P", palette=1, colors=64)  # Image.Palette.ADAPTIVE: few colours, small files


def clip_name(experiment_id: int, seed: int, kind: str) -> str:
    """The store name of one run's clip."""
    return f"{experiment_id}-{seed}-{kind}"


def record_runs(store, experiment_id: int, seeds: list[int] | None = None) -> list[str]:
    """Record the clip of every curriculum and vanilla run (of ``seeds``) on the experiment's target; store them.

    Returns the notes of what could not be recorded (an environment that cannot render, a run
    that kept no model), so that a caller shows them instead of failing.
    """
    import io as _io

    from engine.errors import StoreError
    from engine.method.comparison import RUN_KINDS
    from engine.spec.model import ExperimentSpec
    from engine.training.hyperparameters import ALGORITHM_CLASSES

    exp = store.experiment(experiment_id)
    spec = ExperimentSpec.parse(exp["spec"])
    target = (exp.get("summary") or {}).get("target")
    notes = []
    for (seed, kind), run in sorted(store.runs(experiment_id).items()):
        if kind not in RUN_KINDS or (seeds is not None and seed not in seeds):
            continue
        where = target or (run.get("phases") or [None])[-1]
        if where is None:
            continue
        try:
            model = ALGORITHM_CLASSES[spec.algorithm].load(_io.BytesIO(store.read_run_model(run)), device="cpu")
            store.put_video(
                clip_name(experiment_id, seed, kind), record(model, spec.environment, where, seed=spec.evaluation.seed)
            )
        except (VideoUnavailable, StoreError) as err:
            notes.append(f"seed {seed}, {kind}: {err}")
    return notes


def record_grid_models(store, experiment_id: int) -> list[str]:
    """Record every stored grid model of the experiment on its own combination; the notes of what could not be."""
    from engine.errors import StoreError
    from engine.method import planning
    from engine.spec.keys import grid_keys
    from engine.spec.model import ExperimentSpec

    spec = ExperimentSpec.parse(store.experiment(experiment_id)["spec"])
    keys = grid_keys(spec, held=store.training_keys)
    stored = store.training_keys(keys.values())
    notes = []
    for (seed, combo), key in keys.items():
        if key in stored and store.video(grid_clip_name(key)) is None:
            try:
                record_grid(store, spec, seed, planning.as_dict(spec.names, combo), key=key)
            except (VideoUnavailable, StoreError) as err:
                notes.append(f"seed {seed}, grid model of {combo}: {err}")
    return notes


def grid_clip_name(key: str) -> str:
    """The store name of a grid model's clip (by its training key)."""
    return f"grid-{key}"


def record_grid(store, spec, seed: int, combination: Mapping[str, float], key: str | None = None) -> str:
    """Record the grid model of ``combination`` and ``seed`` acting on its own combination; store it; its name.

    ``key`` is its training's key where the caller has it (``keys.grid_keys`` with ``held``); else it is looked up.

    Raises
    ------
    VideoUnavailable
        If the environment cannot render here.
    """
    import io as _io

    from engine.spec.keys import grid_keys, training_key
    from engine.training.hyperparameters import ALGORITHM_CLASSES

    if key is None:  # one trained before a vectorised step changed too
        held = grid_keys(spec, [seed], held=store.training_keys)
        key = held.get((seed, tuple(combination[n] for n in spec.names))) or training_key(spec, dict(combination), seed)
    model = ALGORITHM_CLASSES[spec.algorithm].load(_io.BytesIO(store.read_model(key)), device="cpu")
    name = grid_clip_name(key)
    store.put_video(name, record(model, spec.environment, combination, seed=spec.evaluation.seed))
    return name
