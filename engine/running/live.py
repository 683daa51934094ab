"""Live progress: what a stage's jobs in flight report (``executors.report``), between their results.

``LiveSteps`` turns one stage's reports into its progress (the steps of unfinished jobs) and, with a
store, into the ``live`` table's curves of the jobs in flight; ``Fanout`` splits the reports of batches
shared by several experiments so that each experiment's ``LiveSteps`` gets its own agents'. Only the
head process uses them: it alone writes the store.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from engine.store.database import Store

__all__ = ["Fanout", "LiveSteps"]


class LiveSteps:
    """What the jobs in flight have reported (``executors.report``): a stage's progress and curves between results.

    ``publish(extra, critical)`` records the stage's progress with ``extra`` steps of
    unfinished jobs added and ``critical``, the most steps any one unfinished job (in flight
    or queued) still has to take of its ``budgets``; at most once a second for reports, at
    once through ``flush``. With ``store`` the curves so far of the jobs in flight go to its
    ``live`` table under ``labels[index]`` (one label per job, or one per agent of a batched
    job), and a job's rows leave it with its result. A report after its job's result is ignored.
    """

    def __init__(
        self,
        publish: Callable[[int, int], None],
        budgets: dict[int, int],
        *,
        store: Store | None = None,
        experiment_id: int = 0,
        stage: str = "",
        labels: dict[int, list[str]] | None = None,
    ) -> None:
        self.publish = publish
        self.budgets = budgets
        self.store, self.experiment_id, self.stage = store, experiment_id, stage
        self.labels = labels if labels is not None else {}
        self.steps: dict[int, int] = {}
        self.curves: dict[str, list] = {}
        self.dirty: set[str] = set()
        self.ended: set[int] = set()
        self._last = 0.0

    def assign(self, labels: dict[int, list[str]], budgets: dict[int, int]) -> None:
        """The jobs to come: each job index's labels (one per agent of a batch) and budget."""
        self.labels.update(labels)
        self.budgets.update(budgets)

    def report(self, index: int, payload: Any) -> None:
        if index in self.ended or not isinstance(payload, dict) or not isinstance(payload.get("steps"), int):
            return
        self.steps[index] = payload["steps"]
        names = self.labels.get(index, [])
        curve = payload.get("curve")
        points = {0: curve} if isinstance(curve, list) else curve if isinstance(curve, dict) else {}
        for agent, new in points.items():
            if isinstance(agent, int) and 0 <= agent < len(names) and isinstance(new, list):
                self.curves.setdefault(names[agent], []).extend(new)
                self.dirty.add(names[agent])
        if len(names) == 1:
            self.dirty.add(names[0])  # its steps moved
        if time.monotonic() - self._last >= 1.0:
            self.flush()

    def end(self, index: int) -> None:
        """Job ``index`` has its result: its steps count there from now on, and its live curves are gone."""
        self.ended.add(index)
        self.steps.pop(index, None)
        names = self.labels.get(index, [])
        for name in names:
            self.curves.pop(name, None)
            self.dirty.discard(name)
        if self.store is not None and names:
            self.store.clear_live(self.experiment_id, names)

    def flush(self) -> None:
        self._last = time.monotonic()
        self.publish(self.extra, self.critical)
        if self.store is not None and self.dirty:
            by_label = {name: i for i, names in self.labels.items() for name in names}
            rows = []
            for name in sorted(self.dirty):
                curve = self.curves.get(name, [])
                single = len(self.labels.get(by_label.get(name, -1), [])) == 1
                steps = self.steps.get(by_label.get(name, -1), 0) if single else int(curve[-1][0]) if curve else 0
                rows.append((name, steps, curve))
            self.store.put_live(self.experiment_id, self.stage, rows)
            self.dirty.clear()

    @property
    def extra(self) -> int:
        return sum(self.steps.values())

    @property
    def critical(self) -> int:
        left = [b - self.steps.get(i, 0) for i, b in self.budgets.items() if i not in self.ended]
        return max(max(left, default=0), 0)


class Fanout:
    """One stage's live reports for several experiments whose runs share batches: each gets its own agents'.

    ``run_jobs`` assigns each job index one ``(experiment, label)`` per agent, and a budget, as
    to a ``LiveSteps``; a batch's report goes to each experiment's ``LiveSteps`` with that
    experiment's agents' curves and steps (its share by agents where the report does not say each's).
    """

    def __init__(self, lives: list[LiveSteps]) -> None:
        self.lives = lives
        self.labels: dict[int, list[tuple[int, str]]] = {}

    def assign(self, labels: dict[int, list[tuple[int, str]]], budgets: dict[int, int]) -> None:
        """Each job's agents as ``(experiment, label)``: each experiment gets its agents' labels and budget share."""
        self.labels.update(labels)
        for index, names in labels.items():
            for k, live in enumerate(self.lives):
                mine = [label for e, label in names if e == k]
                if mine:
                    live.assign({index: mine}, {index: round(budgets.get(index, 0) * len(mine) / len(names))})

    def report(self, index: int, payload: Any) -> None:
        names = self.labels.get(index, [])
        if not names or not isinstance(payload, dict) or not isinstance(payload.get("steps"), int):
            return
        curve = payload.get("curve")
        points = {0: curve} if isinstance(curve, list) else curve if isinstance(curve, dict) else {}
        each = payload.get("agents")
        exact = isinstance(each, list) and len(each) == len(names) and all(isinstance(a, int) for a in each)
        for k, live in enumerate(self.lives):
            agents = [a for a, (e, _) in enumerate(names) if e == k]
            if agents:
                mine = {agents.index(a): p for a, p in points.items() if a in agents}
                # each agent's own steps where the batch says them: a warm-started agent's count its grid model's
                steps = sum(each[a] for a in agents) if exact else payload["steps"] * len(agents) // len(names)
                live.report(index, {"steps": steps, "curve": mine})

    def end(self, index: int) -> None:
        for live in self.lives:
            if index in live.labels:
                live.end(index)
