# The thesis's Table 6.7, rerun: six environments, six curriculum policies, ten seeds.
#
#   python -m engine study studies/thesis.yaml --out docs/study.md             # scale 1: a cluster's work
#   python -m engine study studies/thesis.yaml --scale 0.05 --out docs/study-scale-0.05.md  # a quick look
#
# The protocol was fixed before any curriculum run was looked at, and nothing in it was tuned on
# the seeds it reports (0-9). Three changes came later, each said where it is made: pendulum's values,
# after its vanilla runs on seeds 0-9 broke the rule that vanilla at t must not reach T (the new
# ones were chosen on tuning seeds 100-102 by a rule written first); the two "+mix" policies; and
# pendulum's values again, by docs/study-protocol.md's rule on tuning seeds 200-204, since the set
# before had a target that no controller can reach (docs/study-protocol-tuning.md).
# - Values: three per parameter, spanning easy to hard by the physics, written easy -> hard. The
#   thesis does not list its value sets. The target is named: the hardest combination as written
#   (the last value of each parameter). Each seed orders the values from its own grid
#   (ordering: per-seed), as the thesis's independent runs did, so its start is its own easiest
#   combination and its design cost is its own grid and evaluations. (The first run, in
#   docs/study-first-pass.md, used the experiment's ordering over every seed's grid instead.)
# - Budget: t is the thesis's "maximum iterations" times the scale. Every policy gets exactly t
#   (curriculum.total_timesteps = t), and so does vanilla: all policies are compared at equal steps.
# - Phases: paths have at most 3 nodes (start, one step, target) and k = t / 4, rounded up to whole
#   rollouts. With both earlier phases at their full k, the target phase gets 50 % of the run (37 %
#   with a warm start, whose grid steps count in t), except acrobot_continuous at scale 1, whose
#   2,048-step rollouts round k = 4,301 up to 6,144: 33 % (11 % with a warm start). A phase that
#   ends early leaves the target more. tests/test_study.py checks these shares with phase_over.
# - Grid: each of the 9 combinations trains for t / 8, rounded up to whole rollouts, so a seed's
#   grid is 1.13-1.15 t at scale 1 (acrobot_continuous 2.14 t); its design cost adds the
#   evaluations its graph needs (scope: edges).
# - Rollouts: the zoo's settings assume millions of steps (BipedalWalker's zoo rollout is 65,536
#   steps). At the budgets here a rollout must be small against k, so every environment keeps the
#   zoo's learning settings but collects 1,024 to 2,048 steps per rollout; the note says which.
name: Thesis Table 6.7
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
evaluation: {episodes: 5, seed: 10000, scope: edges}
protocol: {grid_fraction: 0.125, phase_fraction: 0.25, max_phases: 3, window: 10, min_episodes: 10, last_episodes: 10}
# The written protocol (issue 33 #1): the report names the commit that last changed it and whether that
# precedes each environment's results.
protocol_file: docs/study-protocol.md
policies:
  fixed: {policy: fixed}                                   # the thesis: k steps per phase
  threshold: {policy: threshold, reward_threshold: target} # the thesis: k steps, or until the smoothed reward reaches T
  grid-matched: {policy: grid-matched}                     # until the reward the grid model reached there, Eval(M_a, a)
  grid-matched+warm: {policy: grid-matched, warm_start: grid}  # the same, from the stored grid model of the start
  # Added after the four above had run, each with a share fixed before it ran (not tuned): a quarter of
  # every earlier phase's environments play the target (one of 4, two of 8), so the agent keeps meeting it.
  # Exploratory (docs/study-protocol.md): the four above are the primary family; these two are reported in
  # their own rows, outside the primary family's corrections and the bar.
  fixed+mix: {policy: fixed, target_share: 0.25, exploratory: true}
  grid-matched+warm+mix: {policy: grid-matched, warm_start: grid, target_share: 0.25, exploratory: true}
environments:
  pendulum:
    environment: pendulum
    parameters: {g: [8.0, 11.0, 14.0], m: [0.8, 1.1, 1.4]}
    t: 793949
    thesis: {vanilla: -1092.029, curriculum: -325.236, improvement: 0.8596}
    note: >-
      More gravity and a heavier bob need more swings with the same torque limit. The zoo's settings
      with gSDE off and 4 x 512-step rollouts, trained batched: docs/trainer-equivalence-protocol.md's
      TOST pass on these values and settings holds for every run kind and outcome (8 of 8,
      docs/benchmarks.md, "Trainer equivalence (TOST)"). Values chosen by docs/study-protocol.md's rule on tuning seeds
      200-204 (docs/study-protocol-tuning.md): the first candidate, g 10/14/18 and m 1/1.4/1.8, run
      in docs/study-first-pass.md, has a target no controller can swing up from below (benchmarks/pendulum_reach.py:
      Pendulum-v1 clips the speed at 8 rad/s and the torque at 2; a textbook swing-up reaches T from
      4 % of starts); this set's target can be (bound +3.5; the swing-up reaches T from 56 % of
      starts), and SB3's vanilla at t reached T on none of the 5 tuning seeds (-261 to -224).
    spec: {trainer: batched, hyperparameters: {use_sde: false, n_steps: 512}, ordering: per-seed, target: {g: 14.0, m: 1.4}}
  lunar_lander:
    environment: lunar_lander
    parameters: {gravity: [-6.0, -9.0, -11.5], initial_random: [0.0, 1000.0, 2000.0]}
    t: 353894
    thesis: {vanilla: 84.641, curriculum: 93.519, improvement: 0.1358}
    note: >-
      Weaker gravity gives more time to correct; a larger random push at reset needs more correcting.
      The zoo's settings with 4 x 256-step rollouts.
    spec: {n_envs: 4, hyperparameters: {n_steps: 256}, ordering: per-seed, target: {gravity: -11.5, initial_random: 2000.0}}
  lunar_lander_continuous:
    environment: lunar_lander_continuous
    parameters: {gravity: [-6.0, -9.0, -11.5], initial_random: [0.0, 1000.0, 2000.0]}
    t: 309658
    thesis: {vanilla: 119.805, curriculum: 126.885, improvement: 0.2345}
    note: As lunar_lander, with a throttle on each engine.
    spec: {n_envs: 4, hyperparameters: {n_steps: 256}, ordering: per-seed, target: {gravity: -11.5, initial_random: 2000.0}}
    excluded: >-
      no reachable hard target among docs/study-protocol.md's three written candidates at scale 1
      (docs/study-protocol-tuning.md): vanilla at t = 309,658 already reaches T = 150 on 2, 2 and 4 of
      the 5 tuning seeds 200-204 (the rule allows 1), so no candidate is hard at the thesis's budget
  bipedal_walker:
    environment: bipedal_walker
    parameters: {gravity: [-6.0, -10.0, -14.0], initial_random: [0.0, 5.0, 15.0]}
    t: 346214
    thesis: {vanilla: -50.408, curriculum: -68.975, improvement: -0.3682}
    note: >-
      Stronger gravity loads the legs more; a larger push at reset knocks the hull further.
      The zoo's settings with 4 x 256-step rollouts.
    spec: {n_envs: 4, hyperparameters: {n_steps: 256}, ordering: per-seed, target: {gravity: -14.0, initial_random: 15.0}}
    excluded: >-
      no reachable hard target among docs/study-protocol.md's three written candidates at scale 1
      (docs/study-protocol-tuning.md): vanilla at t = 346,214 already reaches T = 0 on 4, 5 and 4 of
      the 5 tuning seeds 200-204 (the rule allows 1), so no candidate is hard at the thesis's budget
  acrobot_continuous:
    environment: acrobot_continuous
    parameters: {torque_multiplier: [1.5, 1.0, 0.6], link_mass: [0.8, 1.0, 1.3]}
    t: 17203
    thesis: {vanilla: -414.2, curriculum: -126.96, improvement: 0.7887}
    note: >-
      Less torque and heavier links need more pumping to swing up. The zoo's acrobot settings with
      8 x 256-step rollouts (the zoo's 16 x 256 would leave one rollout per phase at scale 1).
    spec: {n_envs: 8, ordering: per-seed, target: {torque_multiplier: 0.6, link_mass: 1.3}}
    excluded: >-
      no reachable hard target among docs/study-protocol.md's three written candidates at scale 1
      (docs/study-protocol-tuning.md): vanilla at t = 17,203 reaches T = -50 on none of the tuning seeds
      200-204, but neither does vanilla at 4 x t on any seed of any candidate (its best -101.9), so the
      rule leaves it out of the reported runs
  breakout:
    environment: breakout
    parameters: {paddle_width: [20.0, 12.0, 6.0], paddle_speed: [5.0, 3.0, 2.0]}
    t: 645120
    thesis: {vanilla: 27.5, curriculum: 68.9, improvement: 0.24}
    note: >-
      A narrower, slower paddle misses more balls. The zoo's Atari PPO settings (8 x 128-step
      rollouts) with SB3's CnnPolicy on 4 stacked 84 x 84 frames. A CnnPolicy on 84 x 84 frames
      trains too slowly on 2 CPU cores for the thesis's budgets, so the protocol tunes and runs it at
      scale 0.04 (--scale breakout=0.04), the largest one session affords here
      (benchmarks/study_tuning.py, SCALES), and its claim holds at that scale only.
    spec: {ordering: per-seed, target: {paddle_width: 6.0, paddle_speed: 2.0}}
    excluded: >-
      no reachable hard target among docs/study-protocol.md's three written candidates at scale 0.04
      (docs/study-protocol-tuning.md): vanilla at t = 25,805 reaches T = 200 on none of the 5 tuning
      seeds 200-204, but neither does vanilla at 4 x t on any seed of any candidate (its best 3.5), so
      the rule leaves it out of the reported runs
