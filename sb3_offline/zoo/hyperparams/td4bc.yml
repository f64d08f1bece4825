# TD4-BC (the thesis's discrete TD3+BC) for rl-zoo3:
#   python -m sb3_offline.zoo train --algo td4bc --env LunarLander-v3 --conf-file hyperparams/td4bc.yml \
#       --eval-freq 5000 --eval-episodes 10 --seed 0
#   python -m sb3_offline.zoo train --algo td4bc --env HVACSupermarket-v0 --gym-packages hvac_gym \
#       --conf-file hyperparams/td4bc.yml [--conf-key HVACSupermarket-v0-B-pi-const] -n 50000 --eval-freq 5000
# The bare HVACSupermarket-v0 entry is zone E with the FQI dataset; the other zone/dataset pairs are the
# entries HVACSupermarket-v0-{E,B}-{fqi,pi-const}, selected with --conf-key (rl-zoo3 keys entries by env id).
# Sources: [T61] thesis Table 6.1 (grid alpha x lr; best alpha 5, lr 3e-4), [T62] Table 6.2 (p-freq 3 best,
#          lr 3e-4 kept for its lower variance), [T] thesis text, [P] TD3-BC paper defaults the thesis keeps
#          ("all other hyperparameters are set following the TD3-BC paper settings", §6.1.2), [S] SPEC.md,
#          [O] an Optuna study of benchmarks/optuna/run_studies.py (benchmarks/results/optuna/<study>-summary.json):
#          quick protocol, 5k gradient steps per seed (not the thesis's 1M), 3 seeds a trial; see docs/zoo.md.
# Do NOT add `normalize:` (VecNormalize): the algorithm normalises observations with the dataset's mean/std.

LunarLander-v3: &lunar
  n_timesteps: !!float 1e6                 # [T] §6.1.2: same protocol as TD3-BC, 1M gradient steps
  policy: MlpPolicy                        # [T] §4.3: categorical actor (logits) + twin critics Q(s, .)
  dataset: lunarlander-discrete-medium-v0  # [S] §3 / [T] §5.1.3: medium dataset (random, expert: -params)
  alpha: 5.0                               # [T61] best alpha over the three datasets (total 206.25)
  learning_rate: !!float 3e-4              # [T61] / [T62] best lr, half the seed std of lr 3e-5
  policy_delay: 3                          # [T62] p-freq 3 beats 2 on all datasets (total 213.80)
  target_policy: sample                    # [T] §4.3: a' ~ softmax(pi'(s')) in the critic target
  batch_size: 256                          # [P] mini-batch 256
  tau: 0.005                               # [P] Polyak coefficient
  gamma: 0.99                              # [P] discount
  normalize_observations: true             # [P] states normalised with dataset mean/std (+1e-3)
  policy_kwargs: "dict(net_arch=[256, 256])"  # [P] 256-256 ReLU MLPs
  # [O] study lunar-discrete-medium (20 trials, 5k steps, lunarlander-discrete-medium-thesis-v0 as generated on
  # 2026-12-23) preferred alpha 1.43, lr 9.69e-4, p-freq 2 (mean return -22.6, seed std 28.5) to these values
  # (-114.3, seed std 6.1): more BC and the top of the lr range (1e-3) learn fastest in 5k of the 1M steps. Not
  # evidence for the 1M-step protocol, so this entry keeps the thesis's values and the tuned ones are the entry
  # LunarLander-v3-quick. Study lunar-discrete-sum (12 trials, summed over random / medium / expert) preferred
  # alpha 4.01, lr 4.47e-4, p-freq 1 (156.8, seed std 51.3) to these values (-253.3, seed std 64.5), the gain
  # mostly on expert (205.2 vs -93.4) after 5k steps; same caveat. benchmarks/optuna/recheck.py, 20k steps on
  # seeds 0-2: the medium study's choice is far ahead (151.5 vs -19.7, seed stds 36.1 / 2.3); the sum study's
  # is ahead by 111.4 (140.8 vs 29.4, seed stds 47.9 / 48.7), all of it on medium: on expert (206.0 vs 219.0)
  # and random (-249.0 vs -169.8) the thesis values lead by then; docs/zoo.md.

LunarLander-v3-quick:                      # the 5k-step quick protocol: --conf-key LunarLander-v3-quick
  <<: *lunar
  n_timesteps: 5000                        # [O] the quick protocol of the study (thesis runner's quick: 5k steps)
  dataset: lunarlander-discrete-medium-thesis-v0  # [O] the study's dataset (thesis-matched medium, Table 5.5)
  alpha: 1.43                              # [O] lunar-discrete-medium: the top of 20 trials, 3 seeds each (thesis 5.0)
  learning_rate: !!float 9.69e-4           # [O] lunar-discrete-medium: top trial -22.6 on 3 seeds (thesis 3e-4: -114.3)
  policy_delay: 2                          # [O] lunar-discrete-medium: tuned (thesis 3)

# HVAC (§6.2): the LunarLander-tuned values are kept "for the rest of the experiments" (§6.1.2); the number
# of gradient steps is the one the thesis fine-tunes from (§6.2.1: 50k; 10k/25k/75k/150k via -n).
HVACSupermarket-v0: &hvac                  # zone E (Bergamo), FQI dataset of 2016, evaluated on 2017
  n_timesteps: 50000                       # [T] §6.2.1: the 50 x 10^3-step agent is fine-tuned (Table 6.4's best
                                           #   mean in zone E; zone B's is 75k)
  policy: MlpPolicy                        # [T] §4.3
  dataset: hvac-E-fqi-2016-v0              # [T] §5.2.3: FQI agent trained online during 2016 (~18,092 transitions)
  env_kwargs: {zone: E, year: 2017}       # [T] §6.2: test year 2017, climate zone E
  alpha: 5.0                               # [T61] kept from LunarLander tuning
  learning_rate: !!float 3e-4              # [T61] / [T62]
  policy_delay: 3                          # [T62]
  target_policy: sample                    # [T] §4.3
  action_mask_fn: hvac_gym.action_mask     # [T] Table 5.7 feasibility from the observation (also right for
                                           #   rl-zoo3's separate evaluation env, whose state the model never sees)
  batch_size: 256                          # [P]
  tau: 0.005                               # [P]
  gamma: 0.99                              # [P]
  normalize_observations: true             # [P]
  policy_kwargs: "dict(net_arch=[256, 256])"  # [P]

HVACSupermarket-v0-E-fqi:                  # the same as HVACSupermarket-v0, by its explicit name
  <<: *hvac

HVACSupermarket-v0-E-pi-const:             # zone E, PI-CONST rule-based dataset (3 distinct actions, §5.2.3)
  <<: *hvac
  dataset: hvac-E-pi-const-2016-v0         # [T] §5.2.3: PI-CONST controller during 2016
  # Study hvac-e-pi-const-offline (16 trials of 3 seeds, seeds 0-2; offline objective = minus the held-out TD
  # error): its top trial (alpha 9.92, lr 1.73e-4, p-freq 2: TD error 0.075, seed std 0.020; the thesis values
  # 0.296, seed std 0.120) had a greedy 2017 return of -83.02 (the thesis values -78.11 on the same 3 seeds,
  # which are the best seeds on this data: over 5 seeds the thesis values give -83.36, quick Table 6.6). The
  # offline objective barely ranks the trials online (Spearman 0.26 over 16, p 0.33), and no trial was rechecked
  # over 5 seeds, so none is called best and the thesis values are kept.
  alpha: 5.0                               # [T61]; [O] hvac-e-pi-const-offline: kept (offline top 9.92)
  learning_rate: !!float 3e-4              # [T61] / [T62]; [O] hvac-e-pi-const-offline: kept (offline top 1.73e-4)
  policy_delay: 3                          # [T62]; [O] hvac-e-pi-const-offline: kept (offline top 2)

HVACSupermarket-v0-B-fqi:                  # zone B (Catania), FQI dataset
  <<: *hvac
  dataset: hvac-B-fqi-2016-v0              # [T] §5.2.3
  env_kwargs: {zone: B, year: 2017}       # [T] §6.2: climate zone B, test year 2017

HVACSupermarket-v0-B-pi-const:             # zone B, PI-CONST dataset
  <<: *hvac
  dataset: hvac-B-pi-const-2016-v0         # [T] §5.2.3
  env_kwargs: {zone: B, year: 2017}       # [T] §6.2
