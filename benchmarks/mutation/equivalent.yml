# Equivalent mutants: mutations that cannot change behaviour, so no test can kill them. Each is listed by its
# mutmut name with the reason; benchmarks/mutation/run.py leaves them out of the score (and reports them
# separately). Add one only after reading its diff (`mutmut show NAME` in the module's work folder): a mutant
# that *could* change behaviour is a missing test, not an excuse.
#
# module key (from modules.yml):
#   mutant name: reason
td3bc: {}
hvac_reward_masks_actions:
  hvac_gym.schema.x_action_mask__mutmut_10: "np.array(..., dtype=None) of _MASKS' tuples of Python bools infers dtype bool: the same bool array"
  hvac_gym.schema.x_action_mask__mutmut_12: "dtype=bool dropped: np.array of a tuple of Python bools is a bool array anyway"
  hvac_gym.schema.x_comfort_penalty__mutmut_7: "t_in <= lo instead of <: at t_in == lo the added term lo - t_in is exactly 0.0, as the else branch"
  hvac_gym.schema.x_comfort_penalty__mutmut_12: "t_in >= hi instead of >: at t_in == hi the added term t_in - hi is exactly 0.0, as the else branch"
  hvac_gym.schema.x_validate_action__mutmut_1: "the fast path disabled: a plain int then takes the numbers.Integral branch, int(action) is the same int"
  hvac_gym.schema.x_validate_action__mutmut_18: "reshape(+1) instead of reshape(-1) on an array known to have size 1: the same 1-element array"
  hvac_gym.schema.x_validate_action__mutmut_19: "reshape(-2) instead of reshape(-1): numpy treats any negative size as the unknown dimension, same array"
