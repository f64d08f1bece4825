# Mutation benchmark (benchmarks/mutation/run.py): which code is mutated and which tests may kill it.
# One entry per module. mutmut 3 records which tests call each function (per-test coverage) and runs only
# those on a mutant, but it first runs the whole selection once: keep `tests` narrow (files or node ids) so
# a module takes minutes, not hours, on 2 cores.
#   file:      the source file mutated (relative to the repository root)
#   functions: optional, only mutants of these functions (``name`` or ``Class.method``; default: all)
#   tests:     pytest arguments given to mutmut as the test selection: files, node ids, "-k", "EXPR"
# test_compiled_training_path_matches_eager is left out where it would run: it compares the compiled and the
# eager path of the *same* (mutated) code, so it cannot kill a mutant, and it costs ~11 s per run.
# test_td4bc_critic_matches_analytic_q_on_chain is left out of td4bc's: 440 s of the selection's 1000 s on the
# shared 2-core CPU (paid twice before the first mutant and again by every survivor in train/_target_q);
# the TD target it checks end to end is stated exactly by test_td4bc_contracts.py's target tests.
td4bc:
  file: sb3_offline/td4bc/td4bc.py
  tests: [tests/test_algorithms.py, tests/test_training_edges.py, tests/test_save_resume.py, tests/test_hvac_td4bc.py,
          tests/test_masks.py, tests/test_td4bc_contracts.py, tests/test_actor_update_contracts.py, -k,
          "not compiled and not td3bc and not TD3BC and not analytic_q"]
td3bc:
  file: sb3_offline/td3bc/td3bc.py
  tests: [tests/test_algorithms.py, tests/test_training_edges.py, tests/test_save_resume.py,
          tests/test_td3bc_contracts.py, tests/test_actor_update_contracts.py, -k,
          "(td3 or TD3) and not compiled"]
offline_algorithm:
  file: sb3_offline/common/offline_algorithm.py
  # the base class's contract tests, the save/resume tests, and the training-level tests that state a behaviour of
  # the base class (learn/learn_offline/finetune/save); the rest of the training suite calls the same code without
  # stating more about it, and would cost minutes per surviving mutant (rl-zoo3 and SIGKILL tests: slow, left out;
  # the slow learning tests of test_algorithms.py are covered here by the contract tests' exact checks)
  tests: [tests/test_deprecations.py, 
          tests/test_offline_algorithm_contracts.py,
          tests/test_save_resume.py,
          tests/test_algorithms.py::test_save_load_predicts_identically_without_dataset,
          tests/test_algorithms.py::test_save_load_with_dataset_continues_offline,
          tests/test_algorithms.py::test_normalisation_statistics_come_from_dataset,
          tests/test_algorithms.py::test_learn_offline_drives_sb3_callbacks_once_per_gradient_step,
          tests/test_algorithms.py::test_logger_records_thesis_quantities,
          tests/test_algorithms.py::test_finetune_epsilon_decays_linearly_then_holds,
          tests/test_algorithms.py::test_naive_finetune_drops_bc_term,
          tests/test_algorithms.py::test_no_env_no_dataset_is_a_clear_error,
          tests/test_algorithms.py::test_finetune_adopts_env_spaces_when_built_from_data_alone,
          tests/test_algorithms.py::test_learn_offline_eval_env_and_early_stopping,
          tests/test_algorithms.py::test_sb3_progress_bar_callback_counts_gradient_steps_offline,
          tests/test_training_edges.py::test_custom_features_extractor_is_rejected,
          tests/test_training_edges.py::test_discrete_action_space_must_start_at_zero,
          tests/test_training_edges.py::test_targets_are_polyak_averaged_at_rate_tau,
          tests/test_training_edges.py::test_actor_and_targets_update_every_policy_delay_critic_steps,
          tests/test_training_edges.py::test_progress_bar_logs_plain_lines_with_rate_and_eta_when_not_a_tty,
          tests/test_training_edges.py::test_progress_bar_is_a_rich_bar_on_a_terminal,
          tests/test_training_edges.py::test_finetune_space_mismatch_names_the_shapes_in_one_short_line,
          tests/test_training_edges.py::test_predict_on_a_wrong_shaped_observation_says_expected_and_got,
          -k, "not compiled and not zoo and not sigkill"]
offline_saving:
  file: sb3_offline/common/saving.py
  # save / load, resume state, export, replay buffers (split out of offline_algorithm, issue 27); the base class's test selection
  tests: [tests/test_deprecations.py, 
          tests/test_offline_algorithm_contracts.py,
          tests/test_save_resume.py,
          tests/test_algorithms.py::test_save_load_predicts_identically_without_dataset,
          tests/test_algorithms.py::test_save_load_with_dataset_continues_offline,
          tests/test_algorithms.py::test_normalisation_statistics_come_from_dataset,
          tests/test_algorithms.py::test_learn_offline_drives_sb3_callbacks_once_per_gradient_step,
          tests/test_algorithms.py::test_logger_records_thesis_quantities,
          tests/test_algorithms.py::test_finetune_epsilon_decays_linearly_then_holds,
          tests/test_algorithms.py::test_naive_finetune_drops_bc_term,
          tests/test_algorithms.py::test_no_env_no_dataset_is_a_clear_error,
          tests/test_algorithms.py::test_finetune_adopts_env_spaces_when_built_from_data_alone,
          tests/test_algorithms.py::test_learn_offline_eval_env_and_early_stopping,
          tests/test_algorithms.py::test_sb3_progress_bar_callback_counts_gradient_steps_offline,
          tests/test_training_edges.py::test_custom_features_extractor_is_rejected,
          tests/test_training_edges.py::test_discrete_action_space_must_start_at_zero,
          tests/test_training_edges.py::test_targets_are_polyak_averaged_at_rate_tau,
          tests/test_training_edges.py::test_actor_and_targets_update_every_policy_delay_critic_steps,
          tests/test_training_edges.py::test_progress_bar_logs_plain_lines_with_rate_and_eta_when_not_a_tty,
          tests/test_training_edges.py::test_progress_bar_is_a_rich_bar_on_a_terminal,
          tests/test_training_edges.py::test_finetune_space_mismatch_names_the_shapes_in_one_short_line,
          tests/test_training_edges.py::test_predict_on_a_wrong_shaped_observation_says_expected_and_got,
          -k, "not compiled and not zoo and not sigkill"]
offline_data:
  file: sb3_offline/common/offline_data.py
  # the frozen dataset, normalisation, held-out TD error (split out of offline_algorithm, issue 27); the base class's test selection
  tests: [tests/test_deprecations.py, 
          tests/test_offline_algorithm_contracts.py,
          tests/test_save_resume.py,
          tests/test_algorithms.py::test_save_load_predicts_identically_without_dataset,
          tests/test_algorithms.py::test_save_load_with_dataset_continues_offline,
          tests/test_algorithms.py::test_normalisation_statistics_come_from_dataset,
          tests/test_algorithms.py::test_learn_offline_drives_sb3_callbacks_once_per_gradient_step,
          tests/test_algorithms.py::test_logger_records_thesis_quantities,
          tests/test_algorithms.py::test_finetune_epsilon_decays_linearly_then_holds,
          tests/test_algorithms.py::test_naive_finetune_drops_bc_term,
          tests/test_algorithms.py::test_no_env_no_dataset_is_a_clear_error,
          tests/test_algorithms.py::test_finetune_adopts_env_spaces_when_built_from_data_alone,
          tests/test_algorithms.py::test_learn_offline_eval_env_and_early_stopping,
          tests/test_algorithms.py::test_sb3_progress_bar_callback_counts_gradient_steps_offline,
          tests/test_training_edges.py::test_custom_features_extractor_is_rejected,
          tests/test_training_edges.py::test_discrete_action_space_must_start_at_zero,
          tests/test_training_edges.py::test_targets_are_polyak_averaged_at_rate_tau,
          tests/test_training_edges.py::test_actor_and_targets_update_every_policy_delay_critic_steps,
          tests/test_training_edges.py::test_progress_bar_logs_plain_lines_with_rate_and_eta_when_not_a_tty,
          tests/test_training_edges.py::test_progress_bar_is_a_rich_bar_on_a_terminal,
          tests/test_training_edges.py::test_finetune_space_mismatch_names_the_shapes_in_one_short_line,
          tests/test_training_edges.py::test_predict_on_a_wrong_shaped_observation_says_expected_and_got,
          -k, "not compiled and not zoo and not sigkill"]
offline_finetuning:
  file: sb3_offline/common/finetuning.py
  # fine-tuning and its mid-step resume (split out of offline_algorithm, issue 27); the base class's test selection
  tests: [tests/test_deprecations.py, 
          tests/test_offline_algorithm_contracts.py,
          tests/test_save_resume.py,
          tests/test_algorithms.py::test_save_load_predicts_identically_without_dataset,
          tests/test_algorithms.py::test_save_load_with_dataset_continues_offline,
          tests/test_algorithms.py::test_normalisation_statistics_come_from_dataset,
          tests/test_algorithms.py::test_learn_offline_drives_sb3_callbacks_once_per_gradient_step,
          tests/test_algorithms.py::test_logger_records_thesis_quantities,
          tests/test_algorithms.py::test_finetune_epsilon_decays_linearly_then_holds,
          tests/test_algorithms.py::test_naive_finetune_drops_bc_term,
          tests/test_algorithms.py::test_no_env_no_dataset_is_a_clear_error,
          tests/test_algorithms.py::test_finetune_adopts_env_spaces_when_built_from_data_alone,
          tests/test_algorithms.py::test_learn_offline_eval_env_and_early_stopping,
          tests/test_algorithms.py::test_sb3_progress_bar_callback_counts_gradient_steps_offline,
          tests/test_training_edges.py::test_custom_features_extractor_is_rejected,
          tests/test_training_edges.py::test_discrete_action_space_must_start_at_zero,
          tests/test_training_edges.py::test_targets_are_polyak_averaged_at_rate_tau,
          tests/test_training_edges.py::test_actor_and_targets_update_every_policy_delay_critic_steps,
          tests/test_training_edges.py::test_progress_bar_logs_plain_lines_with_rate_and_eta_when_not_a_tty,
          tests/test_training_edges.py::test_progress_bar_is_a_rich_bar_on_a_terminal,
          tests/test_training_edges.py::test_finetune_space_mismatch_names_the_shapes_in_one_short_line,
          tests/test_training_edges.py::test_predict_on_a_wrong_shaped_observation_says_expected_and_got,
          -k, "not compiled and not zoo and not sigkill"]
buffers:
  file: sb3_offline/common/buffers.py
  # the buffer's own contract tests, plus the training-level tests that state a buffer behaviour (every buffer function
  # is called by every training test, so the whole training suite here would cost minutes per surviving mutant)
  tests: [tests/test_buffers_contracts.py,
          tests/test_training_edges.py::test_next_masks_never_cross_a_seam_between_stitched_envs,
          tests/test_training_edges.py::test_stored_next_action_masks_win_then_action_mask_fn,
          tests/test_training_edges.py::test_next_masks_of_wrong_shape_are_a_dataset_error,
          tests/test_training_edges.py::test_buffer_size_smaller_than_dataset_is_an_error,
          tests/test_training_edges.py::test_action_mask_fn_must_allow_the_logged_actions,
          tests/test_training_edges.py::test_offline_rows_share_memory_with_the_dataset,
          tests/test_training_edges.py::test_eviction_never_writes_into_the_dataset,
          tests/test_training_edges.py::test_chunked_statistics_and_action_scaling_match_the_reference,
          tests/test_training_edges.py::test_truncation_bootstraps_online_and_offline,
          tests/test_training_edges.py::test_target_stops_bootstrapping_exactly_at_terminals,
          tests/test_training_edges.py::test_inferred_next_masks_follow_the_episodes,
          tests/test_algorithms.py::test_dataset_masks_reach_buffer_and_next_state_masks,
          tests/test_algorithms.py::test_buffer_cap_evicts_online_rows_only_unless_asked,
          tests/test_algorithms.py::test_td3bc_maps_dataset_actions_to_scaled_space,
          tests/test_save_resume.py::test_replay_buffer_round_trip_samples_identically,
          tests/test_save_resume.py::test_load_replay_buffer_refuses_pickles]
dataset_masks:
  file: sb3_offline/common/dataset_masks.py
  # the masks of s and s' of a dataset's rows (split out of buffers.py, issue 27); the buffer's test selection
  tests: [tests/test_buffers_contracts.py,
          tests/test_training_edges.py::test_next_masks_never_cross_a_seam_between_stitched_envs,
          tests/test_training_edges.py::test_stored_next_action_masks_win_then_action_mask_fn,
          tests/test_training_edges.py::test_next_masks_of_wrong_shape_are_a_dataset_error,
          tests/test_training_edges.py::test_buffer_size_smaller_than_dataset_is_an_error,
          tests/test_training_edges.py::test_action_mask_fn_must_allow_the_logged_actions,
          tests/test_training_edges.py::test_offline_rows_share_memory_with_the_dataset,
          tests/test_training_edges.py::test_eviction_never_writes_into_the_dataset,
          tests/test_training_edges.py::test_chunked_statistics_and_action_scaling_match_the_reference,
          tests/test_training_edges.py::test_truncation_bootstraps_online_and_offline,
          tests/test_training_edges.py::test_target_stops_bootstrapping_exactly_at_terminals,
          tests/test_training_edges.py::test_inferred_next_masks_follow_the_episodes,
          tests/test_algorithms.py::test_dataset_masks_reach_buffer_and_next_state_masks,
          tests/test_algorithms.py::test_buffer_cap_evicts_online_rows_only_unless_asked,
          tests/test_algorithms.py::test_td3bc_maps_dataset_actions_to_scaled_space,
          tests/test_save_resume.py::test_replay_buffer_round_trip_samples_identically,
          tests/test_save_resume.py::test_load_replay_buffer_refuses_pickles]
datasets_core:
  file: sb3_offline/datasets/core.py
  tests: [tests/test_datasets_core.py, tests/test_datasets_properties.py, tests/test_datasets_formats.py,
          tests/test_datasets_validation.py, tests/test_datasets_contracts.py]
datasets_validation:
  file: sb3_offline/datasets/validation.py
  tests: [tests/test_datasets_core.py, tests/test_datasets_properties.py, tests/test_datasets_validation.py,
          tests/test_datasets_contracts.py]
datasets_errors:
  file: sb3_offline/datasets/errors.py
  # DatasetError and check_keys (split out of validation.py, issue 27): the loaders' and the validators' tests
  tests: [tests/test_datasets_core.py, tests/test_datasets_properties.py, tests/test_datasets_validation.py,
          tests/test_datasets_contracts.py, tests/test_datasets_formats.py]
datasets_registry:
  file: sb3_offline/datasets/registry.py
  # test_datasets_collect.py: only its registry tests (the others do not reach the registry and take minutes;
  # test_make_datasets_cli_quick_continuous needs benchmarks/lunarlander/, which the work folder lacks)
  tests: [tests/test_datasets_core.py, tests/test_datasets_collect.py::test_registry_generate_cache_verify_regenerate,
          tests/test_datasets_collect.py::test_hvac_ids_registered,
          tests/test_datasets_collect.py::test_lunarlander_quick_via_registry, tests/test_datasets_registry.py,
          tests/test_datasets_validation.py, tests/test_registry_contracts.py]
hvac_reward_masks_actions:
  file: hvac_gym/schema.py
  # the reward, the feasibility masks and the handling of the requested action (moved out of env.py)
  functions: [action_mask, _mask_key, _mask_list, validate_action, comfort_penalty, step_reward]
  tests: [tests/test_hvac_env.py, tests/test_hvac_properties.py, tests/test_hvac_schema_contracts.py]
hvac_env_step:
  file: hvac_gym/env.py
  functions: [HVACSupermarketEnv.action_masks, HVACSupermarketEnv._mask_now, HVACSupermarketEnv.step]
  # test_hvac_kpis.py states the reward split, the night cost and the episode KPIs that step() now writes
  # test_hvac_engine.py drives step() on a fake engine of known energy (night cost, cost scope, the last-step flag)
  tests: [tests/test_hvac_env.py, tests/test_hvac_properties.py, tests/test_hvac_schema_contracts.py, tests/test_hvac_kpis.py,
          tests/test_hvac_engine.py]
# The losses both update paths share (issue 27): the shape tests, the closed-form-gradient tests, the single-run
# contract tests and the batched-equals-single tests state every term.
common_losses:
  file: sb3_offline/common/losses.py
  tests: [tests/test_losses.py, tests/test_td4bc_contracts.py, tests/test_td3bc_contracts.py,
          tests/test_actor_update_contracts.py, "tests/test_train_many.py::test_batched_runs_equal_single_runs",
          -k, "not compiled and not analytic_q"]
td4bc_losses:
  file: sb3_offline/td4bc/losses.py
  tests: [tests/test_losses.py, tests/test_td4bc_contracts.py, tests/test_actor_update_contracts.py,
          "tests/test_train_many.py::test_batched_runs_equal_single_runs", -k,
          "not compiled and not td3bc and not TD3BC and not analytic_q"]
td3bc_losses:
  file: sb3_offline/td3bc/losses.py
  tests: [tests/test_losses.py, tests/test_td3bc_contracts.py, tests/test_actor_update_contracts.py, -k,
          "not compiled and not td4bc and not TD4BC"]
