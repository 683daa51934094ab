# Acrobot: torque × link mass, a small budget that finishes in a few minutes on 2 cores.
# Less torque and heavier links make the swing-up harder: at 40k steps PPO reaches about -110
# with full torque and light links, and barely leaves -500 with 0.6 torque and 1.5 kg links.
name: Acrobot torque × link mass
environment: acrobot
parameters:
  torque_multiplier: [1.0, 0.8, 0.6]
  link_mass: [1.0, 1.5]
# The target is named (the least torque, the heaviest links), so each seed orders the values from its
# own grid, as the thesis did: the seeds are independent runs, each charged its own grid.
target: {torque_multiplier: 0.6, link_mass: 1.5}
ordering: per-seed
n_envs: 8
hyperparameters:
  n_steps: 256
  policy_kwargs: {net_arch: [32, 32]}
grid: {timesteps: 32768, last_episodes: 10}
evaluation: {episodes: 3, seed: 10000}
curriculum: {phase_timesteps: 16384, reward_threshold: -150, window: 10, min_episodes: 10}
seeds: [0, 1, 2]    # three seeds give an interval of the paired gain; I and P(C > V) need ten
