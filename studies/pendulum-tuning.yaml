# Choosing the pendulum's value set on tuning seeds that the thesis study does not report.
#
#   python -m engine study studies/pendulum-tuning.yaml --scale 0.05 --out docs/study-tuning.md
#
# studies/thesis.yaml's first pendulum set (g 6/10/14, m 0.6/1/1.4) broke the issue's rule that
# vanilla at t must not solve the target: the experiment's ordering put the light bob last (an
# untrained agent's torque noise moves a light bob more, so it scores worse in t/8 steps), and
# vanilla reached T = -200 on the target (14, 0.6) in t = 39,697 steps.
#
# The candidates below were written down, mild to harsh, before any of them ran. The rule, fixed
# with them: the study takes the mildest candidate whose target (found by the experiment's
# ordering, as in the study) vanilla at t leaves below T on every tuning seed. Mildest, because a
# target that nothing can learn at t is no test of a curriculum either. Only vanilla at t is read
# for the choice; the curriculum runs here (policy fixed, the cheapest) are what the study runner
# needs to run an experiment, and their results were not used.
#
# Outcome (docs/study-tuning.md): pendulum-b's target, (g 18, m 1.4), kept vanilla at t at about
# -1250 on all three seeds (T = -200), so the rule takes pendulum-b and studies/thesis.yaml uses
# it. That is where the thesis's own pendulum stood: its vanilla scored -1092 at t. The harsher
# candidates c and d cannot change the choice; c was stopped part way and d never ran.
name: Pendulum value sets, tuning seeds
seeds: [100, 101, 102]
evaluation: {episodes: 5, seed: 10000, scope: edges}
protocol: {grid_fraction: 0.125, phase_fraction: 0.25, max_phases: 3, window: 10, min_episodes: 10, last_episodes: 10}
policies:
  fixed: {policy: fixed}
environments:
  pendulum-b:
    environment: pendulum
    parameters: {g: [10.0, 14.0, 18.0], m: [1.0, 1.4, 1.8]}
    t: 793949
    spec: {trainer: batched, hyperparameters: {use_sde: false, n_steps: 512}}
  pendulum-c:
    environment: pendulum
    parameters: {g: [10.0, 15.0, 20.0], m: [1.0, 1.5, 2.0]}
    t: 793949
    spec: {trainer: batched, hyperparameters: {use_sde: false, n_steps: 512}}
  pendulum-d:
    environment: pendulum
    parameters: {g: [12.0, 18.0, 24.0], m: [1.2, 1.8, 2.4]}
    t: 793949
    spec: {trainer: batched, hyperparameters: {use_sde: false, n_steps: 512}}
