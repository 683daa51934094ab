# Pendulum: gravity × mass, a small budget that finishes in a few minutes on 2 cores.
name: Pendulum g × m
environment: pendulum
parameters:
  g: [10.0, 13.0, 16.0]
  m: [1.0, 1.3]
# The target is named (the heaviest bob under the strongest gravity), so each seed orders the values
# from its own grid, as the thesis did: the seeds are independent runs, each charged its own grid.
target: {g: 16.0, m: 1.3}
ordering: per-seed
n_envs: 4
hyperparameters:
  n_steps: 512
  policy_kwargs: {net_arch: [32, 32]}
grid: {timesteps: 20480, last_episodes: 10}
evaluation: {episodes: 5, seed: 10000}
curriculum: {phase_timesteps: 10240, reward_threshold: -400, window: 10, min_episodes: 10}
seeds: [0, 1, 2]
