# MiniGrid (a third-party package, pinned in requirements.txt): reach the green square of an empty room.
# The room's size is the parameter: a bigger room means a longer, sparser search. The observation is the
# agent's 7 × 7 view, flattened for an MLP. Success pays 1 - 0.9 × steps / (4 × size²); 0.9 is a quick find.
# (Sizes 5, 7 and 9 were too easy: vanilla solved size 9 on every seed at this budget.)
name: MiniGrid empty room × size
environment:
  gym_id: "minigrid:MiniGrid-Empty-8x8-v0"   # importing minigrid registers its ids
  parameters:
    size: {low: 5, high: 16, default: 8, integer: true, description: "side of the room, walls included (cells)"}
  wrappers: [ImgObsWrapper, FlattenObservation]
parameters:
  size: [6, 11, 16]
target_reward: 0.9
n_envs: 8
hyperparameters: {n_steps: 128, batch_size: 256, n_epochs: 4, ent_coef: 0.01, policy_kwargs: {net_arch: [64, 64]}}
grid: {timesteps: 16384, last_episodes: 20}
evaluation: {episodes: 10, seed: 10000, scope: edges}
curriculum: {phase_timesteps: 16384, total_timesteps: 40960, policy: grid-matched}
seeds: [0, 1, 2]
