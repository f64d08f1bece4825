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
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁ_rows_for__mutmut_10": "row indices made on the default device (CPU) instead of the buffer's: torch indexes a tensor on any device with CPU index tensors, so the same rows are written"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁ_rows_for__mutmut_13": "device dropped from th.arange: as mutmut_10, CPU indices index any device"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁ_rows_for__mutmut_58": "ring row indices made on the CPU: as mutmut_10"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁ_rows_for__mutmut_60": "device dropped from th.as_tensor(rows): as mutmut_10"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁextend__mutmut_23": "put() converts on the default device (CPU) instead of the buffer's: the slice assignment into the buffer's tensor copies across devices anyway (torch copy_), so the same values land on the buffer's device"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁextend__mutmut_25": "device dropped in put(): as mutmut_23"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁextend__mutmut_42": "'borrowed and min(rows) < borrowed' -> 'borrowed or ...': _rows_for grows (new storage, _borrowed_rows = 0) before this check unless the buffer is at its cap with evict_offline, and then the ring starts at row 0, so whenever _borrowed_rows > 0 here min(rows) < _borrowed_rows already holds"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁadd__mutmut_8": "done.reshape(-1) -> reshape(-2): numpy 2 treats any negative size as the one unknown dimension"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁadd__mutmut_16": "info.get('TimeLimit.truncated', False) -> default None: bool(None) is False, the same as bool(False)"
  "sb3_offline.common.buffers.xǁTensorReplayBufferǁadd__mutmut_18": "default dropped from info.get: returns None, and bool(None) is False"
