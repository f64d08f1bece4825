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
datasets_validation:
  sb3_offline.datasets.validation.x_check_keys__mutmut_18: "get_close_matches without n=1 (default 3): only close[0], the best match, is used, and it is the same"
  sb3_offline.datasets.validation.x_check_keys__mutmut_20: "get_close_matches n=2 instead of 1: only close[0], the best match, is used, and it is the same"
  sb3_offline.datasets.validation.x_check_keys__mutmut_32: "warnings.warn(msg, None, ...): a None category is UserWarning, the category given"
  sb3_offline.datasets.validation.x_check_keys__mutmut_35: "warnings.warn without the category argument: the default category is UserWarning, the one given"
  sb3_offline.datasets.validation.x__as_numeric__mutmut_15: "dtype kinds checked against 'XXbiufXX' instead of 'biuf': no numpy dtype has kind 'X', so the same kinds pass"
  sb3_offline.datasets.validation.x__f32__mutmut_2: "errstate(invalid=None): casting bool/int/float arrays to float32 never raises the 'invalid' FP flag (NaN, inf, overflow, underflow checked), so the setting is never consulted"
  sb3_offline.datasets.validation.x__f32__mutmut_4: "errstate without invalid=: casting bool/int/float arrays to float32 never raises the 'invalid' FP flag, so the setting is never consulted"
  sb3_offline.datasets.validation.x__to_bool__mutmut_26: "the 0/1 check also on bool arrays ('XXbXX' is no dtype kind): True/False pass it (== 1 / == 0) and arr != 0 maps them to themselves"
  sb3_offline.datasets.validation.x__to_bool__mutmut_27: "the 0/1 check also on bool arrays ('B' is no dtype kind): True/False pass it and arr != 0 maps them to themselves"
  sb3_offline.datasets.validation.x__to_bool__mutmut_53: "ascontiguousarray(dtype=None): arr is already bool here (a bool input or the result of arr != 0)"
  sb3_offline.datasets.validation.x__to_bool__mutmut_55: "ascontiguousarray without dtype: arr is already bool here (a bool input or the result of arr != 0)"
  sb3_offline.datasets.validation.x__to_masks__mutmut_26: "the 0/1 check also on bool masks ('XXbXX' is no dtype kind): True/False pass it and masks != 0 maps them to themselves"
  sb3_offline.datasets.validation.x__to_masks__mutmut_27: "the 0/1 check also on bool masks ('B' is no dtype kind): True/False pass it and masks != 0 maps them to themselves"
  sb3_offline.datasets.validation.x__to_masks__mutmut_53: "ascontiguousarray(dtype=None): masks are already bool here (a bool input or the result of masks != 0)"
  sb3_offline.datasets.validation.x__to_masks__mutmut_55: "ascontiguousarray without dtype: masks are already bool here (a bool input or the result of masks != 0)"
  sb3_offline.datasets.validation.x__json_check__mutmut_18: "json.dumps(allow_nan=None): the encoder tests allow_nan for truth, None is false like False (NaN still refused, checked)"
  sb3_offline.datasets.validation.x__check_finite__mutmut_9: "range step 1 instead of the chunk size: every chunk still starts at row 0 first, so the first non-finite value found and its index are the same (only slower)"
  sb3_offline.datasets.validation.x__check_finite__mutmut_17: "max(len(arr), 2) instead of 1: the stop only differs for arrays of 0 or 1 rows, where range(0, 1 or 2, 65536) is [0] either way"
  sb3_offline.datasets.validation.x__check_finite__mutmut_18: "0-d arrays loop over range(0, 2, 65536) instead of range(0, 1, 65536): both are [0]"
  sb3_offline.datasets.validation.x__check_finite__mutmut_20: "the whole array instead of the chunk: the first chunk (start 0) then checks everything and finds the same first index (only slower)"
hvac_env_step:
  hvac_gym.env.xǁHVACSupermarketEnvǁstep__mutmut_26: "the lights-closed fallback set to None: unreachable in step, whose slots (07:30 to closing) are all staffed, so lights[s] is 1.0, never None (yeardata._schedules)"
  hvac_gym.env.xǁHVACSupermarketEnvǁstep__mutmut_137: "the T_out guard i + 1 < len(t_out) forced true: it is always true in step, whose last slot (19:00 on 31 December at the latest) is hours before the year's last slot"
  hvac_gym.env.xǁHVACSupermarketEnvǁstep__mutmut_140: "guard i - 1 < len(t_out): true like i + 1 < len(t_out) for every slot step reaches (never within a day of the year's end)"
  hvac_gym.env.xǁHVACSupermarketEnvǁstep__mutmut_141: "guard i + 2 < len(t_out): true like i + 1 < len(t_out) for every slot step reaches (never within a day of the year's end)"
  hvac_gym.env.xǁHVACSupermarketEnvǁstep__mutmut_142: "guard i + 1 <= len(t_out): true like i + 1 < len(t_out) for every slot step reaches (never within a day of the year's end)"
datasets_registry:
  sb3_offline.datasets.registry.x__load_cached__mutmut_14: "warnings.warn(msg, None, ...): a None category is UserWarning, the category given"
  sb3_offline.datasets.registry.x__load_cached__mutmut_17: "warnings.warn without the category argument: the default category is UserWarning, the one given"
  sb3_offline.datasets.registry.x__load_cached__mutmut_24: "warnings.warn(msg, None, ...): a None category is UserWarning, the category given"
  sb3_offline.datasets.registry.x__load_cached__mutmut_27: "warnings.warn without the category argument: the default category is UserWarning, the one given"
  sb3_offline.datasets.registry.x_quick_mode__mutmut_6: "default 'XXXX' instead of '' for an unset variable: neither is one of the true words, so quick mode is off either way (checked)"
datasets_core:
  sb3_offline.datasets.core.xǁOfflineDatasetǁ_feature_name__mutmut_8: "observations[1].size instead of [0].size: every row has the same size, and _feature_name is only called with 2 or more rows (_warn_feature_scales returns below 2)"
  sb3_offline.datasets.core.xǁOfflineDatasetǁsummary__mutmut_78: "actions + start instead of - start: a dataset's own Discrete space always has start 0 (the constructor refuses another start and infers Discrete(n))"
  sb3_offline.datasets.core.xǁOfflineDatasetǁsummary__mutmut_92: "unseen action a - start instead of + start: a dataset's own Discrete space always has start 0 (the constructor refuses another start)"
  sb3_offline.datasets.core.xǁOfflineDatasetǁsummary__mutmut_136: "reshape(len, -2) instead of (len, -1): numpy treats any negative size as the unknown dimension, the same array"
  sb3_offline.datasets.core.xǁOfflineDatasetǁ_infer_action_space__mutmut_132: "Box(...) without dtype=np.float32: gymnasium's Box default dtype is float32, and the bounds are float32 already"
  sb3_offline.datasets.core.xǁOfflineDatasetǁepisode_bounds__mutmut_12: "starts[1:] = dones[:-1] instead of |=: starts[1:] is all False before this line, so both give dones[:-1]"
  sb3_offline.datasets.core.xǁOfflineDatasetǁepisode_bounds__mutmut_27: "reshape(n - 1, -2) instead of (n - 1, -1): numpy treats any negative size as the unknown dimension, the same array"
  sb3_offline.datasets.core.xǁOfflineDatasetǁepisode_bounds__mutmut_37: "reshape(n - 1, -2) instead of (n - 1, -1): numpy treats any negative size as the unknown dimension, the same array"
  sb3_offline.datasets.core.xǁOfflineDatasetǁsplit__mutmut_51: "rng.choice(replace=None): numpy tests replace for truth, None is false like False (distinct episodes, checked)"
