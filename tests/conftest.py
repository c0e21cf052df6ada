"""What several test files share: the ``plaid`` fixture, the command line run as a user
runs it (a fresh interpreter, its exit code and its output)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest


class PlaidCLI:
    """``plaid(*args)`` runs ``plaid ARGS`` to the end; ``plaid.start(*args)`` in the
    background. Arguments may be paths or numbers (they are passed as ``str``)."""

    def command(self, args, pre: str | None = None) -> list[str]:
        """The interpreter's command line. ``pre``: Python run before the CLI starts (to
        hide a package, say ``sys.modules['ray'] = None``)."""
        if pre is None:
            return [sys.executable, "-m", "plaid_cli.cli", *map(str, args)]
        code = (f"import sys; {pre}\nfrom plaid_cli.cli import main; "
                "sys.argv = ['plaid'] + sys.argv[1:]; main()")
        return [sys.executable, "-c", code, *map(str, args)]

    @staticmethod
    def env(extra: dict[str, str] | None = None) -> dict[str, str]:
        # OpenMP threads that wait passively: the tests share the CPUs with each other
        return {**os.environ, "OMP_WAIT_POLICY": "PASSIVE", **(extra or {})}

    def __call__(self, *args, cwd: Path | str | None = None, check: bool = True,
                 timeout: float = 600, env: dict[str, str] | None = None,
                 pre: str | None = None) -> subprocess.CompletedProcess:
        """Run to the end. ``check``: exit code 0. Never a traceback, whatever the code."""
        p = subprocess.run(self.command(args, pre), cwd=cwd, capture_output=True, text=True,
                           timeout=timeout, env=self.env(env))
        if check:
            assert p.returncode == 0, p.stderr + p.stdout
        assert "Traceback" not in p.stderr, p.stderr
        return p

    def start(self, *args, cwd: Path | str | None = None, output: bool = True,
              env: dict[str, str] | None = None) -> subprocess.Popen:
        """Start in the background, SIGINT at its default (a shell that started pytest in
        the background may have set it to "ignore"). ``output``: pipe stdout and stderr
        (text); otherwise discard them."""
        stream = subprocess.PIPE if output else subprocess.DEVNULL
        return subprocess.Popen(
            self.command(args), cwd=cwd, env=self.env(env), stdout=stream, stderr=stream,
            text=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


@pytest.fixture(scope="session")
def plaid() -> PlaidCLI:
    """The ``plaid`` command line (see PlaidCLI)."""
    return PlaidCLI()


# ------------------------------------------------------------------------ the fast tier
#: Tests measured at 7 s or more each on the 2-core machine (the `--durations` report of a
#: full run, 2026-12-18; every parametrisation of each): end-to-end trainings and runs,
#: signals and resumes, Ray clusters, the wheel build. They carry the `slow` marker, so
#: `pytest -m "not slow"` is the quick loop and `pytest tests` (CI) still runs everything.
#: A new slow test belongs here (or gets `@pytest.mark.slow`).
SLOW = {
    "tests/guarantees/test_files.py::test_damaged_checkpoint_on_resume_goes_back_to_the_previous_one",
    "tests/guarantees/test_files.py::test_damaged_checkpoint_without_resume_does_not_wedge_the_output",
    "tests/guarantees/test_files.py::test_damaged_checkpoints_without_a_good_one_restart_from_scratch",
    "tests/guarantees/test_files.py::test_existing_output_needs_force",
    "tests/guarantees/test_files.py::test_output_that_is_an_input_is_refused_even_with_force",
    "tests/guarantees/test_files.py::test_second_writer_of_an_output_exits_3_naming_the_first",
    "tests/guarantees/test_files.py::test_stale_temporary_files_are_removed_by_the_next_writer",
    "tests/guarantees/test_inputs.py::test_a_file_stem_that_is_no_plain_name_needs_a_name_key",
    "tests/guarantees/test_inputs.py::test_an_alias_bomb_is_refused_at_an_alias",
    "tests/guarantees/test_outputs.py::test_a_report_stays_inside_its_folder_and_refreshes_only_its_own_page",
    "tests/guarantees/test_outputs.py::test_an_existing_output_is_refused_without_force",
    "tests/guarantees/test_outputs.py::test_eval_with_no_task_is_refused",
    "tests/guarantees/test_outputs.py::test_validate_refuses_a_missing_input_file",
    "tests/guarantees/test_runs.py::test_a_copied_run_directory_uses_its_own_files",
    "tests/guarantees/test_runs.py::test_a_damaged_checkpoint_does_not_wedge_a_run",
    "tests/guarantees/test_runs.py::test_a_format_1_index_is_migrated_on_read",
    "tests/guarantees/test_runs.py::test_a_kill_between_artifact_and_index_recovers_without_retraining",
    "tests/guarantees/test_runs.py::test_a_second_file_with_the_same_name_is_refused",
    "tests/guarantees/test_runs.py::test_a_step_retrained_because_its_parent_was_keeps_its_finished_version",
    "tests/guarantees/test_runs.py::test_an_unwritable_index_is_an_environment_fault",
    "tests/guarantees/test_runs.py::test_concurrent_runs_under_one_root_stay_consistent",
    "tests/guarantees/test_runs.py::test_other_settings_keep_the_finished_version_and_restore_it",
    "tests/guarantees/test_runs.py::test_prune_never_removes_anything_outside_versions",
    "tests/test_benchmarks.py::test_sb3_vec_env_measures_each_vec_env_in_turn",
    "tests/test_card.py::test_it_refuses_to_overwrite_without_force",
    "tests/test_cli.py::test_eval_scores_the_same_episodes_under_both_reward_presets",
    "tests/test_cli.py::test_help_keeps_square_brackets_and_shows_no_bool_metavar",
    "tests/test_cli.py::test_render_a_policy_on_several_terrains_in_one_gif",
    "tests/test_cli.py::test_runs_option_is_where_run_steps_are_found",
    "tests/test_cli_json.py::test_distill_json_the_student_written",
    "tests/test_cli_json.py::test_inject_json_names_its_parent",
    "tests/test_cli_json.py::test_models_list_json_rows_and_unreadable_files",
    "tests/test_cli_json.py::test_plan_json_per_seed_its_dir_and_steps",
    "tests/test_cli_json.py::test_train_json_the_file_written",
    "tests/test_cli_json.py::test_validate_json_ok_and_not",
    "tests/test_compile.py::test_mutations_give_config_errors_or_plans",
    "tests/test_distill.py::test_cli_distill_anneals_within_its_sample_budget",
    "tests/test_distill.py::test_cli_inject_then_distill",
    "tests/test_overrides.py::test_bad_override_is_a_located_error",
    "tests/test_packaging.py::test_the_wheel_runs_the_quickstart_from_an_empty_folder",
    "tests/test_provenance.py::test_models_show_displays_it",
    "tests/test_ptd_curriculum.py::test_plaid_curriculum_with_ptd_at_the_smoke_budget",
    "tests/test_ray.py::test_killed_worker_and_lost_node_are_retried_and_resume",
    "tests/test_ray.py::test_ray_run_equals_local_and_keeps_cache_and_lock",
    "tests/test_run_progress.py::test_plaid_run_prints_progress_off_a_terminal_and_not_with_quiet",
    "tests/test_run_safety.py::test_changed_or_missing_artifact_reruns_with_what_depends_on_it",
    "tests/test_run_safety.py::test_finished_step_is_reused_across_curricula",
    "tests/test_run_safety.py::test_signal_checkpoints_running_steps_and_rerun_resumes_exactly",
    "tests/test_run_safety.py::test_status_of_a_finished_and_a_changed_run",
    "tests/test_run_safety.py::test_tampered_index_is_a_clear_error",
    "tests/test_runner.py::test_every_strategy_runs_at_the_smoke_budget",
    "tests/test_runner.py::test_kill_9_in_a_long_learn_step_then_resume",
    "tests/test_runner.py::test_only_runs_the_chosen_steps_and_what_they_use",
    "tests/test_runner.py::test_run_then_rerun_is_cached_and_plans_say_why",
    "tests/test_sb3.py::test_plaid_eval_sb3_refuses_a_bad_file_in_one_paragraph",
    "tests/test_sb3.py::test_plaid_eval_sb3_scores_it_with_plaids_evaluation",
    "tests/test_splits.py::test_plaid_eval_uses_the_split_asked_for",
    "tests/test_tensorboard.py::test_cli_distill_and_run_write_one_run_per_step",
    "tests/test_train_cli.py::test_bad_policy_files_are_clear_errors",
    "tests/test_train_cli.py::test_eval_prints_a_table_and_json",
    "tests/test_train_cli.py::test_interrupt_then_resume_loses_nothing",
    "tests/test_train_cli.py::test_render_a_policy",
    "tests/test_train_cli.py::test_train_writes_a_policy_with_its_manifest",
    "tests/test_train_cli.py::test_transfer_with_reset_std",
    "tests/test_transfer_options.py::test_run_threads_the_options_through",
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.nodeid.split("[", 1)[0] in SLOW:
            item.add_marker(pytest.mark.slow)
