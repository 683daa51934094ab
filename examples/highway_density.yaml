# highway-env (a third-party package, pinned in requirements.txt): drive fast in traffic without crashing,
# the traffic-scenario setting of the thesis's first preliminary study. Its parameters live in the
# environment's config dict: denser traffic on fewer lanes is harder. An episode is 30 decisions paying
# up to 1 each (speed, right lane, no crash); a crash ends it. highway-fast-v0 is the package's quick
# variant, and still runs only about 100 steps/s on one core, so this example is small.
name: highway-env traffic density × lanes
environment:
  gym_id: "highway_env:highway-fast-v0"      # importing highway_env registers its ids
  parameters:
    config.vehicles_density: {low: 0.5, high: 3.0, default: 1.0, description: "traffic density (× the default)"}
    config.lanes_count: {low: 2, high: 5, default: 3, integer: true, description: "lanes on the road"}
parameters:
  config.vehicles_density: [1.0, 2.0]
  config.lanes_count: [4, 2]
target_reward: 25
n_envs: 4
hyperparameters: {n_steps: 64, batch_size: 64, n_epochs: 5, learning_rate: 0.0005, policy_kwargs: {net_arch: [64, 64]}}
grid: {timesteps: 2048, last_episodes: 10}
evaluation: {episodes: 5, seed: 10000, scope: edges}
curriculum: {phase_timesteps: 1024, total_timesteps: 4096, policy: grid-matched}
seeds: [0, 1, 2]
