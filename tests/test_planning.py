"""The pure planning steps: the issue's worked example, negative weights, max_phases, ties,
reward-order edges, pooled means and the improvement."""

from __future__ import annotations

import itertools
import math
import random

import networkx as nx
import pytest

from engine.errors import MissingEvaluation, NoPath, PlanningError
from engine.method.planning import (
    combinations,
    distance,
    edge_weights,
    graph_edges,
    improvement,
    index_vector,
    index_vectors,
    least_weight_paths,
    make_plan,
    marginal_means,
    marginal_means_over_seeds,
    mean_over_seeds,
    needed_evaluation_count,
    needed_evaluations,
    order_by_means,
    order_values,
)

PARAMS = {"mass": [2.0, 1.0, 1.5], "torque": [0.5, 1.0]}
TRAIN = {
    (2.0, 0.5): -400.0,
    (2.0, 1.0): -250.0,
    (1.0, 0.5): -200.0,
    (1.0, 1.0): -100.0,
    (1.5, 0.5): -300.0,
    (1.5, 1.0): -180.0,
}
COLS = [(1.0, 1.0), (1.0, 0.5), (1.5, 1.0), (1.5, 0.5), (2.0, 1.0), (2.0, 0.5)]
ROWS = {
    (1.0, 1.0): [-120, -230, -420, -270, -300, -520],
    (1.0, 0.5): [None, -210, None, -330, None, -450],
    (1.5, 1.0): [None, None, -300, -100, -390, -610],
    (1.5, 0.5): [None, None, None, -320, None, -400],
    (2.0, 1.0): [None, None, None, None, -260, -430],
    (2.0, 0.5): [None, None, None, None, None, -420],
}
EVALS = {(a, b): float(r) for a, row in ROWS.items() for b, r in zip(COLS, row, strict=True) if r is not None}


def test_worked_example_marginal_means_and_ordering():
    means = marginal_means(PARAMS, TRAIN)
    assert means["mass"] == pytest.approx({1.0: -150.0, 1.5: -240.0, 2.0: -325.0})
    assert means["torque"] == pytest.approx({1.0: -530 / 3, 0.5: -300.0})
    assert order_values(PARAMS, TRAIN) == {"mass": [1.0, 1.5, 2.0], "torque": [1.0, 0.5]}


def test_worked_example_graph_and_path():
    plan = make_plan(PARAMS, TRAIN, EVALS)
    assert plan.start == (1.0, 1.0) and plan.target == (2.0, 0.5)
    weights = {(e.source, e.target): e.weight for e in plan.edges}
    assert len(weights) == 12
    assert weights[((1.0, 1.0), (1.5, 1.0))] == 300
    assert weights[((1.5, 1.0), (1.5, 0.5))] == -200
    assert weights[((1.0, 1.0), (1.5, 0.5))] == 150
    assert plan.path == [(1.0, 1.0), (1.5, 1.0), (1.5, 0.5), (2.0, 0.5)]
    assert plan.path_cost == 180
    # the alternatives are the next-cheapest paths, in order
    costs = [c for _, c in plan.alternatives]
    assert costs == sorted(costs) and costs[0] >= 180


def test_dijkstra_is_wrong_on_the_worked_example():
    plan = make_plan(PARAMS, TRAIN, EVALS)
    g = nx.DiGraph()
    g.add_weighted_edges_from((e.source, e.target, e.weight) for e in plan.edges)
    wrong = nx.dijkstra_path(g, plan.start, plan.target)
    assert wrong == [(1.0, 1.0), (1.5, 0.5), (2.0, 0.5)]
    assert nx.path_weight(g, wrong, "weight") == 230
    assert plan.path != wrong


def test_max_phases_bounds_the_path():
    plan = make_plan(PARAMS, TRAIN, EVALS, max_phases=3)
    assert len(plan.path) <= 3
    # best 3-node path: via (1.5,0.5) costs 150+80=230, via (1.0,0.5) 110+240=350, ...
    assert plan.path == [(1.0, 1.0), (1.5, 0.5), (2.0, 0.5)] and plan.path_cost == 230
    direct = make_plan(PARAMS, TRAIN, EVALS, max_phases=2)
    assert direct.path == [(1.0, 1.0), (2.0, 0.5)] and direct.path_cost == 400
    with pytest.raises(NoPath):
        make_plan(PARAMS, TRAIN, EVALS, max_phases=1)


def _brute_force(weights, start, target, max_nodes=None):
    g = nx.DiGraph()
    g.add_weighted_edges_from((a, b, w) for (a, b), w in weights.items())
    paths = [p for p in nx.all_simple_paths(g, start, target) if max_nodes is None or len(p) <= max_nodes]
    return sorted((sum(weights[(a, b)] for a, b in itertools.pairwise(p)), p) for p in paths)


@pytest.mark.parametrize("seed", range(20))
def test_least_weight_paths_match_brute_force_with_negative_weights(seed):
    rng = random.Random(seed)
    params = {"a": [0.0, 1.0, 2.0], "b": [0.0, 1.0], "c": [0.0, 1.0]}
    nodes = combinations(params)
    train = {c: rng.uniform(-100, 0) for c in nodes}
    ordering = order_values(params, train)
    edges = graph_edges(ordering, train, "dominance")
    weights = {e: rng.uniform(-50, 50) for e in edges}
    start = tuple(v[0] for v in ordering.values())
    target = tuple(v[-1] for v in ordering.values())
    max_nodes = rng.choice([None, 2, 3, 4])
    expected = _brute_force(weights, start, target, max_nodes)
    got = least_weight_paths(weights, start, target, k=5, max_phases=max_nodes)
    assert [c for _, c in got] == pytest.approx([c for c, _ in expected[:5]])
    assert got[0][0] == expected[0][1]


def test_ties_keep_the_users_order():
    params = {"x": [3.0, 1.0, 2.0], "y": [0.0]}
    train = {(3.0, 0.0): -5.0, (1.0, 0.0): -5.0, (2.0, 0.0): -1.0}
    assert order_values(params, train) == {"x": [2.0, 3.0, 1.0], "y": [0.0]}


def test_reward_order_edges_follow_training_reward_with_index_tiebreak():
    params = {"x": [0.0, 1.0], "y": [0.0, 1.0]}
    train = {(0.0, 0.0): -1.0, (0.0, 1.0): -3.0, (1.0, 0.0): -3.0, (1.0, 1.0): -2.0}
    ordering = order_values(params, train)
    assert ordering == {"x": [0.0, 1.0], "y": [0.0, 1.0]}
    edges = set(graph_edges(ordering, train, "reward-order"))
    n = len(train)
    assert len(edges) == n * (n - 1) // 2
    assert ((0.0, 0.0), (1.0, 1.0)) in edges  # -1 > -2
    assert ((1.0, 1.0), (0.0, 1.0)) in edges  # -2 > -3, against the dominance direction
    # the tie at -3 goes to the lower index vector: (0,1) before (1,0)
    assert ((0.0, 1.0), (1.0, 0.0)) in edges and ((1.0, 0.0), (0.0, 1.0)) not in edges


def test_reward_order_always_joins_start_and_target():
    """Start ranks first and target last, so a chosen pair whose rewards disagree still has a path."""
    params = {"x": [0.0, 1.0, 2.0]}
    train = {(0.0,): -1.0, (1.0,): -2.0, (2.0,): -3.0}
    evals = {(a, b): -1.0 - a[0] - b[0] for a in train for b in train}
    plan = make_plan(params, train, evals, edges="reward-order")
    assert plan.path[0] == (0.0,) and plan.path[-1] == (2.0,)
    backwards = make_plan(params, train, evals, edges="reward-order", start=(2.0,), target=(0.0,))
    assert backwards.path[0] == (2.0,) and backwards.path[-1] == (0.0,)
    assert {(e.source, e.target) for e in backwards.edges} >= {((2.0,), (1.0,)), ((1.0,), (0.0,))}


def test_dominance_refuses_a_start_harder_than_the_target_before_any_evaluation():
    params = {"g": [10.0, 12.0], "m": [1.0, 2.0]}
    train = {(10.0, 1.0): -100.0, (10.0, 2.0): -200.0, (12.0, 1.0): -150.0, (12.0, 2.0): -300.0}
    with pytest.raises(NoPath, match=r"harder in g \(12.0 is harder than 10.0"):
        make_plan(params, train, start=(12.0, 1.0), target=(10.0, 2.0))


def test_missing_evaluation_names_the_pair():
    evals = dict(EVALS)
    del evals[((1.5, 1.0), (1.5, 0.5))]
    with pytest.raises(MissingEvaluation) as info:
        make_plan(PARAMS, TRAIN, evals)
    assert info.value.trained_on == (1.5, 1.0) and info.value.evaluated_on == (1.5, 0.5)


def test_missing_training_reward_is_an_error():
    train = dict(TRAIN)
    del train[(1.5, 1.0)]
    with pytest.raises(PlanningError, match=r"1\.5"):
        make_plan(PARAMS, train)


def test_cycle_is_refused():
    with pytest.raises(PlanningError, match="cycle"):
        least_weight_paths({("a", "b"): 1.0, ("b", "a"): 1.0, ("b", "c"): 1.0}, "a", "c")


def test_pooled_mode_averages_seeds_before_planning():
    seed0 = dict(TRAIN)
    seed1 = {c: r + (50.0 if c[0] == 2.0 else -50.0) for c, r in TRAIN.items()}
    pooled = mean_over_seeds([seed0, seed1])
    assert pooled[(2.0, 0.5)] == pytest.approx(-375.0)
    assert pooled[(1.0, 1.0)] == pytest.approx(-125.0)
    evals_pooled = mean_over_seeds([EVALS, {k: v - 10 for k, v in EVALS.items()}])
    plan = make_plan(PARAMS, pooled, evals_pooled)
    # a constant shift of the evaluations leaves every weight, so the path, unchanged
    assert plan.path == [(1.0, 1.0), (1.5, 1.0), (1.5, 0.5), (2.0, 0.5)]


def test_edge_weights_can_be_negative():
    weights = edge_weights([((1.5, 1.0), (1.5, 0.5))], EVALS)
    assert weights[((1.5, 1.0), (1.5, 0.5))] == -200


def test_plan_without_evaluations_has_only_ordering():
    out = make_plan(PARAMS, TRAIN).to_json()
    assert out["ordering"] == {"mass": [1.0, 1.5, 2.0], "torque": [1.0, 0.5]}
    assert out["marginal_means"]["mass"]["1.0"] == -150
    assert "path" not in out


def test_improvement():
    assert improvement(-200, -600, -300) == pytest.approx(0.75)
    assert improvement(100, 50, 50) == 0
    assert improvement(100, 50, 0) == pytest.approx(-1.0)
    assert math.isnan(improvement(1.0, 1.0, 0.5))


def test_improvement_counts_passing_the_target_as_reaching_it():
    # the CartPole seed of the review: T = 475, V = 500 passed T, so I is undefined, not -776 %
    assert math.isnan(improvement(475.0, 500.0, 417.4))
    assert improvement(475.0, 400.0, 500.0) == 1.0, "passing T closes the whole gap, no more"
    assert improvement(475.0, 375.0, 475.0) == 1.0
    assert distance(-200.0, -150.0) == 0.0 and distance(-200.0, -260.0) == 60.0


# --- what the dashboard and the estimates take from planning ---------------------------


@pytest.mark.parametrize("sizes", [[1], [3], [2, 2], [3, 2], [2, 3, 2], [4, 1, 3]])
@pytest.mark.parametrize("rule", ["dominance", "reward-order"])
def test_needed_evaluations_by_brute_force_and_their_count(sizes, rule):
    params = {f"p{i}": [float(v) for v in range(n)] for i, n in enumerate(sizes)}
    rng = random.Random(sum(sizes))
    rewards = {c: rng.uniform(-500, 0) for c in combinations(params)}
    needed = needed_evaluations(params, rewards, edges=rule)
    # brute force: a model is evaluated at home, and on every b its edges reach
    ordering = order_values(params, rewards)
    pos = {c: tuple(ordering[n].index(v) for n, v in zip(params, c, strict=True)) for c in rewards}
    if rule == "dominance":
        reach = {(a, b) for a in rewards for b in rewards if all(y >= x for x, y in zip(pos[a], pos[b], strict=True))}
    else:
        start, target = tuple(o[0] for o in ordering.values()), tuple(o[-1] for o in ordering.values())
        rank = {c: (0, -rewards[c], pos[c]) for c in rewards} | {start: (-1,), target: (1,)}
        reach = {(a, b) for a in rewards for b in rewards if rank[a] <= rank[b]}
    assert set(needed) == reach
    assert needed == sorted(needed) and len(set(needed)) == len(needed)
    assert needed_evaluation_count(sizes, edges=rule) == len(needed)
    assert needed_evaluation_count(sizes, edges=rule, scope="all") == len(rewards) ** 2
    assert len(needed_evaluations(params, rewards, edges=rule, scope="all")) == len(rewards) ** 2


def test_needed_evaluations_include_a_chosen_target_off_the_default():
    params = {"g": [10.0, 12.0, 14.0]}
    rewards = {(10.0,): -100.0, (12.0,): -200.0, (14.0,): -300.0}
    needed = needed_evaluations(params, rewards, target=(12.0,))
    assert ((12.0,), (12.0,)) in needed


def test_marginal_means_over_seeds_skip_incomplete_seeds():
    by_seed = {0: dict(TRAIN), 1: {c: r + 10.0 for c, r in TRAIN.items()}, 2: {(2.0, 0.5): -1.0}}
    got = marginal_means_over_seeds(PARAMS, by_seed)
    assert set(got["mass"][2.0]) == {0, 1}, "seed 2 has one combination only"
    assert got["mass"][2.0][0] == pytest.approx((-400 - 250) / 2)  # by hand, from TRAIN
    assert got["mass"][2.0][1] == pytest.approx((-400 - 250) / 2 + 10)
    assert got["torque"][1.0][0] == pytest.approx((-250 - 100 - 180) / 3)


def test_order_by_means_is_order_values_of_the_same_means():
    means = marginal_means(PARAMS, TRAIN)
    assert (
        order_by_means(PARAMS, means)
        == order_values(PARAMS, TRAIN)
        == {
            "mass": [1.0, 1.5, 2.0],
            "torque": [1.0, 0.5],
        }
    )


def test_index_vectors_agree_with_index_vector_and_name_a_bad_value():
    ordering = {"mass": [1.0, 1.5, 2.0], "torque": [1.0, 0.5]}
    combos = combinations(PARAMS)
    assert index_vectors(combos, ordering) == {c: index_vector(c, ordering) for c in combos}
    assert index_vectors([(1.5, 0.5)], ordering) == {(1.5, 0.5): (1, 1)}
    with pytest.raises(ValueError, match=r"3\.0"):
        index_vectors([(3.0, 0.5)], ordering)


def test_a_missing_nearest_evaluation_is_named_before_the_graph_is_built_and_a_missing_self_one_reads_so():
    params = {"g": [10.0, 12.0, 14.0], "m": [1.0, 2.0]}
    train = {c: -float(i) for i, c in enumerate(combinations(params))}
    every = {(a, b): 0.0 for a in combinations(params) for b in combinations(params)}
    plan = make_plan(params, train, every)
    assert plan.path[0] == (10.0, 1.0) and plan.path[-1] == (14.0, 2.0)
    without_self = {k: v for k, v in every.items() if k != ((12.0, 1.0), (12.0, 1.0))}
    with pytest.raises(MissingEvaluation, match=r"trained on \(12.0, 1.0\) has no evaluation on \(12.0, 1.0\) itself"):
        make_plan(params, train, without_self)
    # a long edge's pair is still checked with the weights
    without_long = {k: v for k, v in every.items() if k != ((10.0, 1.0), (14.0, 2.0))}
    with pytest.raises(MissingEvaluation) as err:
        make_plan(params, train, without_long)
    assert (err.value.trained_on, err.value.evaluated_on) == ((10.0, 1.0), (14.0, 2.0))
