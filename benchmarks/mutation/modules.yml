# Mutation benchmark (benchmarks/mutation/run.py): which code is mutated and which tests may kill it.
# One entry per module. mutmut 3 records which tests call each function (per-test coverage) and runs only
# those on a mutant, but it first runs the whole selection once: keep `tests` narrow (files or node ids) so
# a module takes minutes, not hours, on 2 cores.
#   file:      the source file mutated (relative to the repository root)
#   functions: optional, only mutants of these functions (``name`` or ``Class.method``; default: all)
#   tests:     pytest arguments given to mutmut as the test selection: files, node ids, "-k", "EXPR"
# test_compiled_training_path_matches_eager is left out where it would run: it compares the compiled and the
# eager path of the *same* (mutated) code, so it cannot kill a mutant, and it costs ~11 s per run.
td4bc:
  file: sb3_offline/td4bc/td4bc.py
  tests: [tests/test_algorithms.py, tests/test_training_edges.py, tests/test_save_resume.py, tests/test_hvac_td4bc.py,
          tests/test_masks.py, -k, "not compiled and not td3bc and not TD3BC"]
td3bc:
  file: sb3_offline/td3bc/td3bc.py
  tests: [tests/test_algorithms.py, tests/test_training_edges.py, tests/test_save_resume.py, -k,
          "(td3 or TD3) and not compiled"]
offline_algorithm:
  file: sb3_offline/common/offline_algorithm.py
  tests: [tests/test_offline_algorithm_contracts.py, tests/test_algorithms.py, tests/test_training_edges.py,
          tests/test_save_resume.py, tests/test_threads.py, -k, "not compiled"]
buffers:
  file: sb3_offline/common/buffers.py
  tests: [tests/test_buffers_contracts.py, tests/test_algorithms.py, tests/test_training_edges.py, tests/test_save_resume.py,
          -k, "not compiled"]
datasets_core:
  file: sb3_offline/datasets/core.py
  tests: [tests/test_datasets_core.py, tests/test_datasets_properties.py, tests/test_datasets_formats.py,
          tests/test_datasets_validation.py]
datasets_validation:
  file: sb3_offline/datasets/validation.py
  tests: [tests/test_datasets_core.py, tests/test_datasets_properties.py, tests/test_datasets_validation.py]
datasets_registry:
  file: sb3_offline/datasets/registry.py
  tests: [tests/test_datasets_core.py, tests/test_datasets_collect.py, tests/test_datasets_registry.py,
          tests/test_datasets_validation.py]
hvac_reward_masks_actions:
  file: hvac_gym/schema.py
  # the reward, the feasibility masks and the handling of the requested action (moved out of env.py)
  functions: [action_mask, _mask_key, _mask_list, validate_action, comfort_penalty, step_reward]
  tests: [tests/test_hvac_env.py, tests/test_hvac_properties.py]
hvac_env_step:
  file: hvac_gym/env.py
  functions: [HVACSupermarketEnv.action_masks, HVACSupermarketEnv._mask_now, HVACSupermarketEnv.step]
  tests: [tests/test_hvac_env.py, tests/test_hvac_properties.py]
