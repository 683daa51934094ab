"""The method's mathematics, pure and torch-free: planning, phase rules, the comparison and its statistics.

- ``planning``: combinations, marginal means, orderings, the curriculum graph, edge weights, least-weight paths, I;
- ``phases``: when a curriculum run's phase ends, and what each of its environments plays;
- ``comparison``: each seed's row of the comparison on the target, and an experiment's summary;
- ``stats``: paired gains over seeds, intervals with measured coverage, p-values, Holm;
- ``plan_input``: ``engine plan``'s input (rewards a user supplies), checked field by field, then planned.
"""
