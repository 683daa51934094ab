"""Training and evaluating agents, and training along a designed curriculum in your own code.

- ``jobs``: the picklable jobs a worker runs (grid training, evaluation, curriculum or vanilla run);
- ``sb3``: stable-baselines3 training: grid trainings, curriculum runs and their phase switches, vanilla runs;
- ``evaluation``: scoring a model on combinations (vectorised where a family steps to the bit as gymnasium does);
- ``batched``, ``batched_agents``, ``batched_envs``: the batched PPO trainer, its stacked agents and its envs;
- ``curriculum``, ``callbacks``: the take-home curriculum (``Curriculum``, ``CurriculumEnv``, ``CurriculumCallback``);
- ``hyperparameters``, ``metrics``, ``reporting``, ``videos``: SB3's settings, the logged metrics,
  a job's progress reports, rollout clips.

Import from the module: this package's face imports nothing, so ``engine.training.curriculum`` stays torch-free.
"""
