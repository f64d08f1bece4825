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
