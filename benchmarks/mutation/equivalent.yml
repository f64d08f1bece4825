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
