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
