"""Running experiments: the pipeline and its stages, where jobs run, and an experiment's life.

- ``pipeline``: preflight, then run (or resume) one experiment or several that share batches;
- ``stages/``: grid -> evaluate -> plan -> curriculum -> vanilla -> compare, each doing only what the store lacks;
- ``executors``: where jobs run (in process, a local pool, Ray); ``live``: what jobs in flight report;
- ``lifecycle``: start, resume, cancel, the worker's queue loop; ``launcher``: one detached worker per store;
- ``estimates``: what a spec costs before it runs; ``study``: a study file expanded and run in order.

Planning-side modules (``estimates``, ``lifecycle``) import no torch; the stages import training on use.
"""
