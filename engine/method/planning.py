"""The method's mathematics: ordering, curriculum graph, edge weights and paths.

Pure functions of rewards: no torch, no gymnasium. A combination is a tuple of values in
the order the parameters were declared; ``Combination`` dicts (name -> value) appear only
at the edges of the program (JSON, the store, the UI).

Example
-------
>>> params = {"mass": [2.0, 1.0], "torque": [0.5, 1.0]}
>>> rewards = {(2.0, 0.5): -400.0, (2.0, 1.0): -250.0, (1.0, 0.5): -200.0, (1.0, 1.0): -100.0}
>>> order_values(params, rewards)
{'mass': [1.0, 2.0], 'torque': [1.0, 0.5]}
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import networkx as nx

from engine.errors import MissingEvaluation, NoPath, PlanningError

__all__ = [
    "EDGE_RULES",
    "Edge",
    "Plan",
    "as_dict",
    "as_tuple",
    "combinations",
    "distance",
    "edge_weights",
    "graph_edges",
    "improvement",
    "index_vector",
    "index_vectors",
    "least_weight_paths",
    "make_plan",
    "marginal_means",
    "marginal_means_over_seeds",
    "mean_over_seeds",
    "needed_evaluation_count",
    "needed_evaluations",
    "order_by_means",
    "order_values",
    "phase_thresholds",
    "required_evaluations",
]

EDGE_RULES = ("dominance", "reward-order")

Combo = tuple[float, ...]


def combinations(parameters: Mapping[str, Sequence[float]]) -> list[Combo]:
    """Every combination of values, in the order the values were given.

    >>> combinations({"a": [1.0, 2.0], "b": [3.0]})
    [(1.0, 3.0), (2.0, 3.0)]
    """
    return list(itertools.product(*parameters.values()))


def as_dict(names: Sequence[str], combo: Combo) -> dict[str, float]:
    """The combination as a mapping from parameter name to value."""
    return dict(zip(names, combo, strict=True))


def as_tuple(names: Sequence[str], combination: Mapping[str, float]) -> Combo:
    """The combination mapping as a tuple in parameter order.

    Raises
    ------
    PlanningError
        If the mapping does not name exactly the given parameters.
    """
    if set(combination) != set(names):
        raise PlanningError(f"combination {dict(combination)} must name exactly the parameters {list(names)}")
    return tuple(float(combination[n]) for n in names)


def marginal_means(
    parameters: Mapping[str, Sequence[float]], train_rewards: Mapping[Combo, float]
) -> dict[str, dict[float, float]]:
    """For each parameter p and value v, the mean training reward over combinations with p = v.

    Raises
    ------
    PlanningError
        If a combination of the grid has no training reward.
    """
    _require_all(parameters, train_rewards)
    means: dict[str, dict[float, float]] = {}
    for i, (name, values) in enumerate(parameters.items()):
        means[name] = {}
        for v in values:
            rewards = [r for c, r in train_rewards.items() if c[i] == v]
            means[name][v] = math.fsum(rewards) / len(rewards)
    return means


def marginal_means_over_seeds(
    parameters: Mapping[str, Sequence[float]], train_rewards: Mapping[int, Mapping[Combo, float]]
) -> dict[str, dict[float, dict[int, float]]]:
    """Each seed's marginal means, by parameter, then value, then seed.

    Only the seeds whose grid is complete are included: a seed with a combination that
    has no training reward yet is left out, rather than given a mean of fewer values.

    >>> params = {"g": [10.0, 12.0]}
    >>> by_seed = {0: {(10.0,): -100.0, (12.0,): -300.0}, 1: {(10.0,): -200.0}}
    >>> marginal_means_over_seeds(params, by_seed)
    {'g': {10.0: {0: -100.0}, 12.0: {0: -300.0}}}
    """
    combos = combinations(parameters)
    complete = {s: r for s, r in train_rewards.items() if all(c in r for c in combos)}
    per_seed = {s: marginal_means(parameters, r) for s, r in complete.items()}
    return {n: {v: {s: m[n][v] for s, m in per_seed.items()} for v in vs} for n, vs in parameters.items()}


def order_by_means(
    parameters: Mapping[str, Sequence[float]], means: Mapping[str, Mapping[float, float]]
) -> dict[str, list[float]]:
    """Each parameter's values from easy to hard: highest mean first, ties in the given order.

    >>> order_by_means({"g": [10.0, 12.0, 14.0]}, {"g": {10.0: -5.0, 12.0: -1.0, 14.0: -5.0}})
    {'g': [12.0, 10.0, 14.0]}
    """
    return {name: sorted(values, key=lambda v, m=means[name]: -m[v]) for name, values in parameters.items()}


def order_values(
    parameters: Mapping[str, Sequence[float]], train_rewards: Mapping[Combo, float]
) -> dict[str, list[float]]:
    """Each parameter's values from easy to hard: highest marginal mean first, ties in given order."""
    return order_by_means(parameters, marginal_means(parameters, train_rewards))


def index_vector(combo: Combo, ordering: Mapping[str, Sequence[float]]) -> tuple[int, ...]:
    """The positions of the combination's values in the ordering (0 = easiest).

    Raises
    ------
    ValueError
        If a value is not in its parameter's ordering.
    """
    return tuple(list(values).index(v) for v, values in zip(combo, ordering.values(), strict=True))


def index_vectors(combos: Iterable[Combo], ordering: Mapping[str, Sequence[float]]) -> dict[Combo, tuple[int, ...]]:
    """``index_vector`` of many combinations at once, with one lookup table per parameter.

    A 256-combination report holds 131,072 evaluations, so the dashboard looks their ends up here.

    >>> index_vectors([(2.0, 3.0), (1.0, 3.0)], {"a": [2.0, 1.0], "b": [3.0]})
    {(2.0, 3.0): (0, 0), (1.0, 3.0): (1, 0)}
    """
    positions = []
    for values in ordering.values():
        position: dict[float, int] = {}
        for i, v in enumerate(values):
            position.setdefault(v, i)
        positions.append(position)
    out = {}
    for c in combos:
        if c not in out:
            try:
                out[c] = tuple(p[v] for v, p in zip(c, positions, strict=True))
            except KeyError:
                out[c] = index_vector(c, ordering)  # raises the ValueError that names the value
    return out


def graph_edges(
    ordering: Mapping[str, Sequence[float]],
    train_rewards: Mapping[Combo, float] | None = None,
    rule: str = "dominance",
    *,
    start: Combo | None = None,
    target: Combo | None = None,
) -> list[tuple[Combo, Combo]]:
    """The edges of the curriculum graph, easy to hard.

    Parameters
    ----------
    ordering : mapping
        Each parameter's values, easy to hard.
    train_rewards : mapping, optional
        Needed by the ``reward-order`` rule.
    rule : {"dominance", "reward-order"}
        ``dominance``: a->b iff b != a and every index of b >= that of a.
        ``reward-order``: a->b iff b's training reward is lower than a's, ties broken by
        index vector (the lower vector is the easier); ``start`` ranks first and
        ``target`` last, whatever their rewards, so a path between them always exists.
    start, target : tuple, optional
        The curriculum's ends, for the ``reward-order`` rule.

    Returns
    -------
    list of (a, b)
        Sorted by the index vectors of a, then b.
    """
    nodes = combinations(ordering)
    idx = {c: index_vector(c, ordering) for c in nodes}
    if rule == "dominance":
        edges = [
            (a, b)
            for a in nodes
            for b in nodes
            if a != b and all(ib >= ia for ia, ib in zip(idx[a], idx[b], strict=True))
        ]
    elif rule == "reward-order":
        if train_rewards is None:
            raise PlanningError("the reward-order edge rule needs the training rewards")
        _require_all(ordering, train_rewards)
        rank = {c: (0, -train_rewards[c], idx[c]) for c in nodes}
        if start is not None:
            rank[start] = (-1,)
        if target is not None and target != start:
            rank[target] = (1,)
        edges = [(a, b) for a in nodes for b in nodes if rank[a] < rank[b]]
    else:
        raise PlanningError(f"edges: unknown rule {rule!r}; allowed: {', '.join(EDGE_RULES)}")
    return sorted(edges, key=lambda e: (idx[e[0]], idx[e[1]]))


def required_evaluations(edges: Iterable[tuple[Combo, Combo]], nodes: Iterable[Combo]) -> set[tuple[Combo, Combo]]:
    """The (trained on, evaluated on) pairs that the edge weights need: each edge and each node's own."""
    pairs = {(c, c) for c in nodes}
    pairs.update(edges)
    return pairs


def needed_evaluations(
    parameters: Mapping[str, Sequence[float]],
    train_rewards: Mapping[Combo, float],
    *,
    edges: str = "dominance",
    scope: str = "edges",
    start: Combo | None = None,
    target: Combo | None = None,
    ordering_rewards: Mapping[Combo, float] | None = None,
) -> list[tuple[Combo, Combo]]:
    """The (trained on, evaluated on) pairs that one plan needs evaluated, sorted.

    ``scope`` ``all`` needs every pair; ``edges`` only each graph edge, each node's own
    evaluation, and the target's (which the comparison reports as the grid model's reward).
    ``ordering_rewards`` as in ``make_plan``.

    >>> params = {"g": [10.0, 12.0]}
    >>> needed_evaluations(params, {(10.0,): -1.0, (12.0,): -2.0})
    [((10.0,), (10.0,)), ((10.0,), (12.0,)), ((12.0,), (12.0,))]
    """
    combos = combinations(parameters)
    if scope == "all":
        return [(a, b) for a in combos for b in combos]
    if scope != "edges":
        raise PlanningError(f"evaluation.scope: unknown scope {scope!r}; allowed: all, edges")
    plan = make_plan(
        parameters, train_rewards, edges=edges, start=start, target=target, ordering_rewards=ordering_rewards
    )
    pairs = required_evaluations([(e.source, e.target) for e in plan.edges], combos)
    return sorted(pairs | {(plan.target, plan.target)})


def needed_evaluation_count(sizes: Sequence[int], *, edges: str = "dominance", scope: str = "edges") -> int:
    """How many pairs ``needed_evaluations`` returns for a grid of these value counts, before any training.

    The count does not depend on the rewards: dominance pairs every combination with each
    one at least as hard in every parameter (itself included); reward-order with each one
    after it in a total order.

    >>> needed_evaluation_count([3, 2]), needed_evaluation_count([3, 2], edges="reward-order")
    (18, 21)
    """
    n = math.prod(sizes)
    if scope == "all":
        return n * n
    if edges == "dominance":
        return math.prod(k * (k + 1) // 2 for k in sizes)
    return n * (n + 1) // 2


def edge_weights(
    edges: Iterable[tuple[Combo, Combo]], evaluations: Mapping[tuple[Combo, Combo], float]
) -> dict[tuple[Combo, Combo], float]:
    """W(a->b) = Eval(M_a, a) - Eval(M_a, b): the reward the model of a loses when moved to b.

    Raises
    ------
    MissingEvaluation
        If an edge's pair, or its source's own evaluation, is missing. ``trained_on`` and
        ``evaluated_on`` name the missing pair.
    """
    weights = {}
    for a, b in edges:
        _require_pair(a, b, evaluations)
        weights[(a, b)] = evaluations[(a, a)] - evaluations[(a, b)]
    return weights


def _require_pair(a: Combo, b: Combo, evaluations: Mapping[tuple[Combo, Combo], float]) -> None:
    """Refuse an edge a → b whose weight lacks Eval(M_a, a) or Eval(M_a, b) (``MissingEvaluation``)."""
    for pair in ((a, a), (a, b)):
        if pair not in evaluations:
            raise MissingEvaluation(pair[0], pair[1])


def least_weight_paths(
    weights: Mapping[tuple[Combo, Combo], float],
    start: Combo,
    target: Combo,
    *,
    k: int = 1,
    max_phases: int | None = None,
) -> list[tuple[list[Combo], float]]:
    """The ``k`` paths of least total weight from ``start`` to ``target``, best first.

    Exact with negative weights, which Dijkstra is not: labels are pushed through the
    graph in topological order, each node keeping its ``k`` best partial paths (per
    number of nodes when ``max_phases`` bounds it). Ties go to the lexicographically
    smaller path.

    Parameters
    ----------
    weights : mapping
        (a, b) -> weight of the edge a->b.
    start, target : tuple
        The first and last combinations.
    k : int
        How many paths to return at most.
    max_phases : int, optional
        The most nodes (phases) a path may have, start and target included.

    Returns
    -------
    list of (path, cost)
        Up to ``k`` simple paths; the first is the least-weight one.

    Raises
    ------
    PlanningError
        If the graph has a cycle.
    NoPath
        If no path (within ``max_phases``) joins ``start`` and ``target``.

    Examples
    --------
    >>> w = {("a", "b"): 5.0, ("b", "c"): -4.0, ("a", "c"): 2.0}
    >>> least_weight_paths(w, "a", "c", k=2)
    [(['a', 'b', 'c'], 1.0), (['a', 'c'], 2.0)]
    """
    graph = nx.DiGraph()
    graph.add_nodes_from([start, target])
    graph.add_weighted_edges_from((a, b, w) for (a, b), w in weights.items())
    if not nx.is_directed_acyclic_graph(graph):
        cycle = nx.find_cycle(graph)
        raise PlanningError(f"the curriculum graph has a cycle through {cycle[0][0]}; paths need a DAG")
    if max_phases is not None and max_phases < 1:
        raise PlanningError(f"max_phases: {max_phases} is not allowed; it must be at least 1")
    if start == target:
        return [([start], 0.0)]
    useful = (nx.descendants(graph, start) | {start}) & (nx.ancestors(graph, target) | {target})
    sub = graph.subgraph(useful)
    # labels[node][length] -> best partial paths, as (cost, path); length 0 stands for "any"
    labels: dict[Combo, dict[int, list[tuple[float, tuple[Combo, ...]]]]] = {n: {} for n in sub}
    labels[start] = {1 if max_phases else 0: [(0.0, (start,))]}
    for u in nx.lexicographical_topological_sort(sub, key=str):
        for length, partials in labels[u].items():
            nxt = length + 1 if max_phases else 0
            if max_phases and nxt > max_phases:
                continue
            for v in sub.successors(u):
                w = sub[u][v]["weight"]
                bucket = labels[v].setdefault(nxt, [])
                bucket.extend((c + w, (*p, v)) for c, p in partials)
                bucket[:] = heapq.nsmallest(k, bucket)
    found = heapq.nsmallest(k, itertools.chain.from_iterable(labels.get(target, {}).values()))
    if not found:
        limit = f" with at most {max_phases} phases" if max_phases else ""
        raise NoPath(f"no path from {start} to {target}{limit} in the curriculum graph")
    return [(list(p), c) for c, p in found]


@dataclass(frozen=True)
class Edge:
    """One edge of the curriculum graph, with its weight (None before evaluation)."""

    source: Combo
    target: Combo
    weight: float | None = None


@dataclass(frozen=True)
class Plan:
    """Everything planning derives from the rewards of one seed (or of the pooled seeds).

    ``path`` and ``alternatives`` are empty when no evaluations were given.
    """

    names: tuple[str, ...]
    ordering: dict[str, list[float]]
    """The ordering the graph's edges follow (the experiment's, unless each seed orders on its own)."""
    marginal_means: dict[str, dict[float, float]]
    """This seed's own marginal means."""
    start: Combo
    target: Combo
    edges: list[Edge]
    own_ordering: dict[str, list[float]] = field(default_factory=dict)
    """The ordering this seed's own training rewards give: a diagnostic when it is not ``ordering``."""
    path: list[Combo] = field(default_factory=list)
    path_cost: float | None = None
    alternatives: list[tuple[list[Combo], float]] = field(default_factory=list)

    def to_json(self) -> dict:
        """The plan in the JSON shape of ``python -m engine plan``."""
        d = lambda c: as_dict(self.names, c)  # noqa: E731
        out: dict = {
            "ordering": self.ordering,
            "own_ordering": self.own_ordering or self.ordering,
            "marginal_means": {n: {str(v): m for v, m in vm.items()} for n, vm in self.marginal_means.items()},
            "start": d(self.start),
            "target": d(self.target),
        }
        if self.path:
            out["edges"] = [{"source": d(e.source), "target": d(e.target), "weight": e.weight} for e in self.edges]
            out["path"] = [d(c) for c in self.path]
            out["path_cost"] = self.path_cost
            out["alternatives"] = [{"path": [d(c) for c in p], "cost": cost} for p, cost in self.alternatives]
        return out


def make_plan(
    parameters: Mapping[str, Sequence[float]],
    train_rewards: Mapping[Combo, float],
    evaluations: Mapping[tuple[Combo, Combo], float] | None = None,
    *,
    edges: str = "dominance",
    start: Combo | None = None,
    target: Combo | None = None,
    max_phases: int | None = None,
    alternatives: int = 3,
    ordering_rewards: Mapping[Combo, float] | None = None,
) -> Plan:
    """Everything the method plans from the grid: ordering, curriculum graph, edge weights and paths.

    ``ordering_rewards`` (default ``train_rewards``) set the ordering, the ``reward-order``
    edges and the default ends: pass the seed-averaged training rewards so that every
    seed's graph follows the experiment's ordering and ends at the same target, while its
    weights come from its own ``evaluations``. ``start`` defaults to the easiest
    combination (all indices 0), ``target`` to the hardest. Without ``evaluations`` the
    plan holds only the orderings, the marginal means and the unweighted edges.
    ``alternatives`` is how many paths besides the best to keep.

    Raises
    ------
    NoPath
        If no edge path leads from ``start`` to ``target`` (a chosen start that the
        ordering puts harder than the target in some parameter, under ``dominance``).
    """
    names = tuple(parameters)
    means = marginal_means(parameters, train_rewards)
    own = order_values(parameters, train_rewards)
    by = train_rewards if ordering_rewards is None else ordering_rewards
    ordering = own if ordering_rewards is None else order_values(parameters, by)
    start = start if start is not None else tuple(v[0] for v in ordering.values())
    target = target if target is not None else tuple(v[-1] for v in ordering.values())
    ends = index_vector(start, ordering), index_vector(target, ordering)
    if evaluations is not None and edges == "dominance" and all(a <= b for a, b in zip(*ends, strict=True)):
        # before the graph, which a big grid takes long to build (a start past the target: NoPath says so below)
        _require_nearest(ordering, evaluations)
    pairs = graph_edges(ordering, by, edges, start=start, target=target)
    _require_path(pairs, start, target, ordering)
    if evaluations is None:
        return Plan(names, ordering, means, start, target, [Edge(a, b) for a, b in pairs], own)
    weights = edge_weights(pairs, evaluations)
    paths = least_weight_paths(weights, start, target, k=1 + alternatives, max_phases=max_phases)
    return Plan(
        names,
        ordering,
        means,
        start,
        target,
        [Edge(a, b, weights[(a, b)]) for a, b in pairs],
        own,
        path=paths[0][0],
        path_cost=paths[0][1],
        alternatives=paths[1:],
    )


def mean_over_seeds(per_seed: Sequence[Mapping]) -> dict:
    """The key-wise mean of several seeds' rewards (pooled mode); keys missing in a seed are left out."""
    common = set(per_seed[0]).intersection(*per_seed[1:]) if per_seed else set()
    return {k: math.fsum(s[k] for s in per_seed) / len(per_seed) for k in per_seed[0] if k in common}


def distance(target: float, reward: float) -> float:
    """δ(R) = max(0, T − R): how far a reward falls short of the target; reaching or passing T is 0.

    >>> distance(-200.0, -350.0), distance(475.0, 500.0)
    (150.0, 0.0)
    """
    return max(0.0, target - reward)


def improvement(target: float, vanilla: float, curriculum: float) -> float:
    """I = (δ(V) − δ(C)) / δ(V): the share of vanilla's shortfall from the target that the curriculum closes.

    δ(R) = max(0, T − R), so passing the target counts as reaching it, not as a distance:
    with |T − R| (the thesis's Eq. 6.1, equal to this wherever neither run passes T) a
    vanilla run 25 above T made a curriculum run at T look 100 % worse. Returns a fraction
    (0.25 = +25 %); NaN when vanilla reaches the target (δ(V) = 0): no share of a zero
    shortfall can be closed. At most 1 (the curriculum reaches T); unbounded below.

    >>> improvement(-200.0, -600.0, -300.0)
    0.75
    >>> improvement(475.0, 400.0, 500.0)
    1.0
    >>> improvement(475.0, 500.0, 417.0)
    nan
    """
    gap = distance(target, vanilla)
    if gap == 0:
        return math.nan
    return (gap - distance(target, curriculum)) / gap


def _require_path(
    pairs: Sequence[tuple[Combo, Combo]], start: Combo, target: Combo, ordering: Mapping[str, Sequence[float]]
) -> None:
    """Refuse, before any evaluation, a start and target that no chain of edges joins."""
    if start == target:
        return
    graph = nx.DiGraph(list(pairs))
    if start in graph and target in graph and nx.has_path(graph, start, target):
        return
    names = list(ordering)
    harder = [
        f"{n} ({s} is harder than {t}: easy to hard is {list(ordering[n])})"
        for n, s, t in zip(names, start, target, strict=True)
        if list(ordering[n]).index(s) > list(ordering[n]).index(t)
    ]
    why = f"; the ordering puts the start harder in {', '.join(harder)}" if harder else ""
    raise NoPath(
        f"no easy-to-hard path from start {as_dict(names, start)} to target {as_dict(names, target)}{why}. "
        "Name a start that is at least as easy as the target in every parameter, or use edges: reward-order"
    )


def _require_nearest(ordering: Mapping[str, Sequence[float]], evaluations: Mapping[tuple[Combo, Combo], float]) -> None:
    """Refuse, before any graph is built, evaluations that lack a pair every dominance graph needs.

    Each combination short of the hardest has an edge to the next value of each parameter, so
    it needs its own evaluation and those. (The longer edges are checked with their weights.)

    Raises
    ------
    MissingEvaluation
        Naming the first such pair that is missing.
    """
    values = [list(v) for v in ordering.values()]
    for combo in itertools.product(*values):
        index = [vs.index(v) for v, vs in zip(combo, values, strict=True)]
        for p, i in enumerate(index):
            if i + 1 < len(values[p]):
                _require_pair(combo, (*combo[:p], values[p][i + 1], *combo[p + 1 :]), evaluations)


def _require_all(parameters: Mapping[str, Sequence[float]], train_rewards: Mapping[Combo, float]) -> None:
    missing = [c for c in combinations(parameters) if c not in train_rewards]
    if missing:
        names = list(parameters)
        shown = ", ".join(str(as_dict(names, c)) for c in missing[:5])
        more = f" and {len(missing) - 5} more" if len(missing) > 5 else ""
        raise PlanningError(f"train_rewards: no training reward for {shown}{more}")


def phase_thresholds(
    policy: str,
    path: Sequence[tuple],
    reward_threshold: float | None,
    self_evaluation: Mapping[tuple, float],
) -> list[float | None]:
    """The reward at which each phase of ``path`` may end early (None: it trains its k steps).

    ``threshold``: R for every phase (the thesis). ``fixed``: none. ``grid-matched``: each
    node's Eval(M_a, a) from ``self_evaluation`` (node -> the grid model's reward on its own
    node), for every phase but the target's, which trains its k steps (or the rest of B).
    """
    if policy == "fixed":
        return [None] * len(path)
    if policy == "threshold":
        return [reward_threshold] * len(path)
    if policy == "grid-matched":
        return [float(self_evaluation[a]) for a in path[:-1]] + [None]
    raise ValueError(f"unknown curriculum policy {policy!r}")
