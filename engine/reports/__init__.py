"""What a store's results say: one experiment's report, a study's report, and TensorBoard files.

- ``experiment``: the read model of one experiment (``experiment_report``, ``experiment_overview``);
- ``study``: a study's report from the store, its Markdown, and the JSON read back;
- ``event_files``: an experiment's curves as TensorBoard event files.
"""
