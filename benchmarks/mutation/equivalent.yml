# Equivalent mutants: mutations that cannot change behaviour, so no test can kill them. Each is listed by its
# mutmut name with the reason; benchmarks/mutation/run.py leaves them out of the score (and reports them
# separately). Add one only after reading its diff (`mutmut show NAME` in the module's work folder): a mutant
# that *could* change behaviour is a missing test, not an excuse.
#
# module key (from modules.yml):
#   mutant name: reason
td3bc:
  "sb3_offline.td3bc.td3bc.xǁTD3BCǁ_setup_model__mutmut_15": "0.1 / np.ones(dim) for 0.1 * np.ones(dim): both are the array of 0.1s (x / 1 == x * 1 exactly in floating point), the same exploration std"
td4bc:
  "sb3_offline.td4bc.td4bc.xǁTD4BCǁ_store_transition__mutmut_5": "np.array(new_obs) for np.array(new_obs, copy=True): np.array copies by default, the same new array"
  "sb3_offline.td4bc.td4bc.xǁTD4BCǁ_current_masks__mutmut_8": "reshape(+1, obs_dim) for reshape(-1, obs_dim): the observation holds one row (TD4BC, as SB3 with support_multi_env=False, refuses more than one env), so both give (1, obs_dim)"
  "sb3_offline.td4bc.td4bc.xǁTD4BCǁ_current_masks__mutmut_9": "reshape(-2, obs_dim) for reshape(-1, obs_dim): numpy 2 reads any negative size as the one inferred dimension, the same shape"
  "sb3_offline.td4bc.td4bc.xǁTD4BCǁ_store_transition__mutmut_23": "reshape(len(dones), -2) for reshape(len(dones), -1): numpy 2 reads any negative size as the one inferred dimension, the same shape"
  "sb3_offline.td4bc.td4bc.xǁTD4BCǁ_sample_action__mutmut_15": "np.ones(..., dtype=None) for dtype=bool: the all-feasible rows are only read by np.flatnonzero, which gives the same indices for float ones"
  "sb3_offline.td4bc.td4bc.xǁTD4BCǁ_sample_action__mutmut_17": "np.ones((n_envs, n)) without dtype=bool: the all-feasible rows are only read by np.flatnonzero, which gives the same indices for float ones"
  "sb3_offline.td4bc.td4bc.xǁTD4BCǁ_store_transition__mutmut_35": "np.asarray(dones, dtype=None) for dtype=bool: SB3's VecEnvs (and a checkpoint's pending step) give dones as a bool array already, the same boolean index"
  "sb3_offline.td4bc.td4bc.xǁTD4BCǁ_store_transition__mutmut_37": "np.asarray(dones) without dtype=bool: SB3's VecEnvs (and a checkpoint's pending step) give dones as a bool array already, the same boolean index"
  "sb3_offline.td4bc.td4bc.xǁTD4BCǁpredict__mutmut_15": "reshape(-2, obs_dim) for reshape(-1, obs_dim): numpy 2 reads any negative size as the one inferred dimension, the same shape"
  "sb3_offline.td4bc.td4bc.xǁTD4BCǁpredict__mutmut_19": "a single observation gets the masks (1, n) instead of (n,): the policy makes it a batch of one, both broadcast the same over its (1, n) logits, and the action is squeezed back (checked: same actions, same shape, greedy and sampled)"
  "sb3_offline.td4bc.td4bc.xǁTD4BCǁpredict__mutmut_20": "ndim >= 1 for ndim > 1: a single observation gets the masks (1, n) instead of (n,), which the policy applies to its batch of one the same way (see predict__mutmut_19)"
  "sb3_offline.td4bc.td4bc.xǁTD4BCǁpredict__mutmut_26": "np.asarray(action_masks, dtype=None) for dtype=bool: both readers, check_feasible and the policy's predict, convert with dtype=bool themselves"
  "sb3_offline.td4bc.td4bc.xǁTD4BCǁpredict__mutmut_28": "np.asarray(action_masks) without dtype=bool: both readers, check_feasible and the policy's predict, convert with dtype=bool themselves"
  "sb3_offline.td4bc.td4bc.xǁTD4BCǁ_sample_action__mutmut_34": "eps 2.0 for 1.0 before learning_starts: random() in [0, 1) is below both, every action is random either way"
  "sb3_offline.td4bc.td4bc.xǁTD4BCǁ_sample_action__mutmut_37": "random(None) for random(n_envs) with the one env TD4BC accepts: one draw from the same stream either way, and np.flatnonzero of the scalar comparison gives the same [0] or []"
  "sb3_offline.td4bc.td4bc.xǁTD4BCǁ_sample_action__mutmut_38": "random() <= eps for < eps: differs only when the draw equals eps exactly (eps in (0, 1]: a double in [0, 1) hits a given value with probability 2**-53 per step), no observable change"
  "sb3_offline.td4bc.td4bc.xǁTD4BCǁ_sample_action__mutmut_40": "reshape(None) for reshape(n_envs): numpy's reshape(None) keeps the shape, which is already (n_envs,) = (1,)"
  "sb3_offline.td4bc.td4bc.xǁTD4BCǁpredict__mutmut_35": "reshape(-2, n) for reshape(-1, n): numpy 2 reads any negative size as the one inferred dimension, the same shape"
  "sb3_offline.td4bc.td4bc.xǁTD4BCǁpredict__mutmut_39": "episode_start=None for episode_start: TD4BC's policy is not recurrent and its predict never reads episode_start"
  "sb3_offline.td4bc.td4bc.x_resolve_callable__mutmut_11": "fn.rpartition(':') for fn.partition(':'): the two differ only for a path with two colons, and then both raise the same ValueError('cannot import ...') (no module name can hold a ':', no attribute set by def or class either)"
