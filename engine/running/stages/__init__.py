"""The pipeline's stages, one module per stage or group of stages, each a function of the run's shared state.

In the order the stages run (``engine.running.pipeline`` calls them):

- ``state``: ``StageRun``, what the stages of one experiment share (spec, store, id, executor,
  progress, clocks, its grid's combinations, seeds and keys) and the helpers they all use
  (progress, cancel checks, how jobs go to the executor); ``Progress``;
- ``grid``: every (combination, seed) trained once; each seed's training rewards;
- ``evaluate``: the pairs the plans will read (``plan.needed_evaluations``) evaluated once; the
  stored evaluations read back;
- ``plan``: each seed's ordering, graph and path, made and stored; and, asked before the
  evaluations, which pairs each seed's plan reads;
- ``curriculum``: a fresh agent along each seed's path, for several experiments at once where
  their runs share batches;
- ``vanilla``: the baseline runs (t, t + design cost, domain randomization) and each seed's
  design cost; runs scored on other episodes scored again;
- ``compare``: the comparison on the experiment's one target, stored as its summary.

Every stage looks in the store first and does only what is missing. A module imports only
those above it in this list (``plan`` reads the stored evaluations, so it comes after
``evaluate`` though it names the pairs to evaluate), so no two import each other.
"""
