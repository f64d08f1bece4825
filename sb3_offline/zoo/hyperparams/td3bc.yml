# TD3+BC (Fujimoto & Gu 2021) for rl-zoo3: python -m sb3_offline.zoo train --algo td3bc --env LunarLanderContinuous-v3 \
#     --conf-file hyperparams/td3bc.yml --eval-freq 5000 --eval-episodes 10 --seed 0
# Sources: [T] thesis §6.1.1 ("all the hyperparameters were set following the original TD3-BC paper"),
#          [P] Fujimoto & Gu 2021, Table/Appendix C; [S] product brief SPEC.md §2-3.
# Do NOT add `normalize:` (rl-zoo3's VecNormalize): observations are normalised with the frozen dataset's
# mean/std by the algorithm itself (normalize_observations); the CLI refuses a VecNormalize request.
# [O] study lunar-continuous-medium-td3bc (benchmarks/results/optuna/; quick protocol: 14 trials x 3 seeds x 5k
#     gradient steps, not the thesis's 1M, on lunarlander-continuous-medium-thesis-v0 as generated on 2026-12-23).
#     Its best, trial 12 of 14: alpha 1.56, lr 9.31e-4, policy delay 2, mean return 190.3 (seed std 11.1) against
#     the paper's values 86.8 (32.2). Its learning rate is near the top of the search range (1e-3): at 5k steps
#     the fastest learner wins. Trained 20k steps on seeds 0-2 (benchmarks/optuna/recheck.py) the paper's values
#     are slightly ahead: 231.4 (seed std 3.3) against 224.1 (6.9). So LunarLanderContinuous-v3 keeps the paper's
#     values and the tuned ones are the entry LunarLanderContinuous-v3-quick (5k steps only).
# Other datasets: -params dataset:"'lunarlander-continuous-random-v0'" (or a path to an .npz / .hdf5).

LunarLanderContinuous-v3: &lunar
  n_timesteps: !!float 1e6                   # [T] §6.1.1: trained for 1 million gradient steps
  policy: MlpPolicy                          # [P] deterministic actor + twin critics
  dataset: lunarlander-continuous-medium-v0  # [S] §3 / [T] §5.1.3: medium dataset (random, expert: -params)
  alpha: 2.5                                 # [T] §6.1.1 / [P]: RL-BC balance
  learning_rate: !!float 3e-4                # [P] Adam 3e-4
  batch_size: 256                            # [P] mini-batch 256
  tau: 0.005                                 # [P] Polyak coefficient
  gamma: 0.99                                # [P] discount
  policy_delay: 2                            # [P] every 2 critic updates
  target_policy_noise: 0.2                   # [P] target policy smoothing noise N(0, 0.2)
  target_noise_clip: 0.5                     # [P] noise clipped to [-0.5, 0.5]
  normalize_observations: true               # [P] states normalised with dataset mean/std (+1e-3)
  policy_kwargs: "dict(net_arch=[256, 256])" # [P] 256-256 ReLU MLPs for actor and critics

LunarLanderContinuous-v3-quick:              # the 5k-step quick protocol: --conf-key LunarLanderContinuous-v3-quick
  <<: *lunar
  n_timesteps: 5000                          # [O] the study's protocol (thesis runner's quick: 5k steps)
  dataset: lunarlander-continuous-medium-thesis-v0  # [O] the study's dataset (Table 5.4's medium)
  alpha: 1.56                                # [O] lunar-continuous-medium-td3bc: tuned, best of 14 trials (paper 2.5)
  learning_rate: !!float 9.31e-4             # [O] lunar-continuous-medium-td3bc: tuned, 190.3 (paper 3e-4: 86.8)
  policy_delay: 2                            # [O] lunar-continuous-medium-td3bc: tuned (paper 2)
