# Equivalent mutants: mutations that cannot change behaviour, so no test can kill them. Each is listed by its
# mutmut name with the reason; benchmarks/mutation/run.py leaves them out of the score (and reports them
# separately). Add one only after reading its diff (`mutmut show NAME` in the module's work folder): a mutant
# that *could* change behaviour is a missing test, not an excuse.
#
# module key (from modules.yml):
#   mutant name: reason
td3bc: {}
buffers:
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁfrom_dataset__mutmut_15": "capacity=1 dropped (default 1024): add_dataset replaces the initial allocation by the dataset's own rows (capacity = len(dataset)) before from_dataset returns; only the size of a transient, discarded allocation differs"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁfrom_dataset__mutmut_19": "capacity=1 -> 2: as mutmut_15, the initial allocation is discarded by add_dataset before the buffer is returned"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁload_state_dict__mutmut_116": "values.to(device=None, dtype=...): the slice assignment into the buffer's tensor copies across devices anyway (torch copy_), so the rows land on the buffer's device either way; only an intermediate copy differs"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁload_state_dict__mutmut_118": "device argument dropped from values.to(...): as mutmut_116, the slice assignment copies onto the buffer's device"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁload_state_dict__mutmut_117": "values.to(..., dtype=None): the slice assignment into the buffer's tensor casts to its dtype anyway (same rounding as .to(dtype)); only an intermediate copy differs"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁload_state_dict__mutmut_119": "dtype argument dropped from values.to(...): as mutmut_117, the slice assignment casts to the buffer's dtype"
  "sb3_offline.common.buffers.x_scale_box_actions__mutmut_8": "low.reshape(-1) -> reshape(-2): numpy 2 treats any negative size as the one unknown dimension, so the result is the same flat array"
  "sb3_offline.common.buffers.x_scale_box_actions__mutmut_16": "high.reshape(-1) -> reshape(-2): as mutmut_8"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁ_rows_for__mutmut_4": "size + n <= max_size -> < max_size: exactly at the cap the ring branch runs instead, but it has n free rows and appends them one by one at the same positions (rows >= n_offline, so n_offline is unchanged) and grows the storage the same way"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁextend__mutmut_42": "'borrowed and min(rows) < borrowed' -> 'borrowed or ...': _rows_for grows (new storage, _borrowed_rows = 0) before this check unless the buffer is at its cap with evict_offline, and then the ring starts at row 0, so whenever _borrowed_rows > 0 here min(rows) < _borrowed_rows already holds"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁadd__mutmut_8": "done.reshape(-1) -> reshape(-2): numpy 2 treats any negative size as the one unknown dimension"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁadd__mutmut_16": "info.get('TimeLimit.truncated', False) -> default None: bool(None) is False, the same as bool(False)"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁadd__mutmut_18": "default dropped from info.get: returns None, and bool(None) is False"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁextend__mutmut_44": "min(rows) < borrowed -> <=: whenever _borrowed_rows > 0 at this check the buffer is at its cap over the dataset's rows (see mutmut_42), so min(rows) < _borrowed_rows = len(dataset) either way"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁextend__mutmut_53": "put(observations, None, ...): .to(None) keeps the dtype and the slice assignment into the float32 field casts exactly as .to(float32) would"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁextend__mutmut_62": "put(next_observations, None, ...): as mutmut_53"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁextend__mutmut_117": "put(action_masks, None, ...): the slice assignment into the bool field casts (nonzero -> True) exactly as .to(bool) would"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁextend__mutmut_129": "put(next_action_masks, None, ...): as mutmut_117"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁsample__mutmut_12": "th.randint(0, size, ...) -> th.randint(size, ...): the one-bound form draws from [0, size) too, the same draws from the same generator"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁ_adopt__mutmut_14": "order='C' -> order='c': numpy accepts the order letter in either case"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁ_adopt__mutmut_17": "'tensor if on the CPU else tensor.to(device)' -> always tensor.to(device): .to() of a tensor already on that device returns the same tensor (no copy), so the CPU case is unchanged"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁadd_dataset__mutmut_80": "terminals read as bool instead of float32: _adopt converts them to a float32 tensor anyway (True -> 1.0), the same values"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁadd_dataset__mutmut_82": "dtype dropped when reading terminals: as mutmut_80, _adopt converts to float32"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁadd_dataset__mutmut_92": "all-True stand-in masks made as float ones: _adopt converts them to bool (1.0 -> True), the same masks"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁadd_dataset__mutmut_94": "dtype dropped from np.ones: as mutmut_92"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁ_adopt__mutmut_20": "the CPU test compares with 'XXcpuXX': a CPU tensor then goes through .to(cpu), which returns the same tensor (no copy, see mutmut_17)"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁ_adopt__mutmut_21": "the CPU test compares with 'CPU': as mutmut_20"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁ__init____mutmut_18": "action_dim always from np.prod(action_space.shape): a Discrete space's shape is (), and np.prod(()) is 1, the value of the discrete branch"
offline_algorithm:
  "sb3_offline.common.offline_algorithm.xǁOfflineAlgorithmǁload_replay_buffer__mutmut_1": "default of truncate_last_traj (SB3's HerReplayBuffer option, documented as without effect here): the argument is never read"
  "sb3_offline.common.offline_algorithm.xǁOfflineAlgorithmǁpredict__mutmut_5": "episode_start passed as None: SB3's BasePolicy.predict ignores episode_start (it only matters to recurrent policies, which TD3BC/TD4BC never are)"
  "sb3_offline.common.offline_algorithm.xǁOfflineAlgorithmǁvalidation_td_error__mutmut_1": "default batch_size 4096 -> 4097: only how many held-out rows are evaluated at once changes; the summed squared errors are the same (test_validation_td_error_is_the_mean_squared_td_error_over_every_batch checks 4096, 5 and 1 agree)"
  "sb3_offline.common.offline_algorithm.xǁ_StepRecorderǁ__init____mutmut_1": "default of complete_pending (False -> True) of the private callback: its one caller, finetune, always passes complete_pending=resume"
  "sb3_offline.common.offline_algorithm.xǁOfflineAlgorithmǁfinetune__mutmut_129": "callback=None becomes [None]: it is wrapped in ConvertCallback(None), whose _on_step returns True and does nothing, so the callbacks behave the same"
  "sb3_offline.common.offline_algorithm.xǁOfflineAlgorithmǁfinetune__mutmut_143": "progress_bar=None instead of False for SB3's learn: SB3 only tests it for truth, None and False both add no bar"
  "sb3_offline.common.offline_algorithm.xǁOfflineAlgorithmǁfinetune__mutmut_150": "progress_bar=False dropped: SB3's learn defaults to False"
