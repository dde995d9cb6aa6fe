"""Shared fixtures.  Nothing here (or in any test) spawns a rerun viewer."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "disable")

#: At most this many test processes for ``-n auto`` (pyproject's addopts): the tests that start
#: commands start worker processes of their own, so more test processes than cores only queue.
MAX_XDIST_WORKERS = 4

#: Skips that CI (CI=true, .ci/run) accepts, as (substring of the reason, why it is expected there).
#: Any other skip fails a CI session: a test that silently stops running is a hole in the suite.
ALLOWED_CI_SKIPS = (
    ("no zsh", "the CI image need not have zsh; bash completion is tested"),
)


#: The `slow` tests (pytest -m "not slow" leaves them out): each took 1.5 s or more, measured with
#: -n 2 on a loaded 2-core machine (pytest --durations=0), by file, by function (every parameter).
#: A test may also carry @pytest.mark.slow itself.  A name here that matches no test fails a CI session.
SLOW = {
    "test_api.py": {"test_run_writes_the_outputs_and_reads_them_back", "test_the_example_of_docs_api_runs"},
    "test_browser.py": {"test_recording_replays_in_a_real_browser"},
    "test_cli.py": {"test_csv_on_request_holds_the_same_numbers_as_parquet", "test_no_record_removes_a_stale_recording",
                    "test_run_refuses_to_overwrite_an_earlier_run_without_force", "test_run_writes_all_outputs",
                    "test_start_up_imports_no_viewer_plotting_or_optimiser"},
    "test_cli_ux.py": {"test_reproduce_shows_progress_and_ends_with_replay_and_the_report",
                       "test_run_ends_with_its_files_and_the_replay_command",
                       "test_sweep_draws_progress_on_a_terminal_only_and_not_with_quiet",
                       "test_tune_counts_runs_over_the_budget_with_the_one_display",
                       "test_version_names_the_installed_versions"},
    "test_faults.py": {"test_a_sweep_goes_on_past_every_fault_and_resumes_cleanly",
                       "test_an_update_that_swallows_the_watchdog_is_ended_in_bounded_time",
                       "test_run_ends_failed_naming_the_controller_with_its_data",
                       "test_workers_are_forked_only_from_a_process_without_threads_that_could_hold_a_lock",
                       "test_workers_end_when_the_sweep_is_killed"},
    "test_figures.py": {"test_a_run_that_blew_up_still_draws", "test_build_figures_returns_drawn_figures"},
    "test_fuzzy.py": {"test_gradient_equals_finite_differences"},
    "test_gym.py": {"test_check_env_of_stable_baselines3_passes_without_warnings", "test_a_builtin_controller_as_a_policy_is_its_own_run",
                    "test_a_pd_policy_reproduces_tt3000_run_pd_on_paper_bit_for_bit",
                    "test_the_environment_example_of_docs_gym_runs", "test_the_policy_as_controller_example_of_docs_gym_runs"},
    "test_hardening.py": {"test_a_sweep_writes_only_into_a_new_empty_or_sweep_directory"},
    "test_iafc.py": {"test_cli_run_on_paper_ends_ok", "test_ideal_case_tracks_within_one_degree",
                     "test_learning_acts_within_a_run_on_paper", "test_passes_the_contract_kit",
                     "test_printed_controller_without_supervisor_diverges_on_paper_with_it_stays_bounded",
                     "test_projection_keeps_the_bounds_and_G_hat_invertible_under_huge_gains",
                     "test_projection_with_default_bounds_and_gains_stays_inside",
                     "test_sampled_controller_converges_to_the_continuous_time_laws",
                     "test_startup_transient_on_paper_is_the_continuous_time_laws",
                     "test_supervisor_drives_V_e_below_V_bar_and_keeps_it_bounded_with_a_wrong_prior",
                     "test_supervisor_with_adaptation_and_a_wrong_prior",
                     "test_the_supervisor_bounds_are_the_designer_models_extremes_over_its_grid",
                     "test_torque_limit_clips_both_signs", "test_uncapped_supervisor_overshoots_in_one_period_and_diverges"},
    "test_layers.py": {"test_no_third_party_simulator_in_controllers"},
    "test_loop.py": {"test_halving_sim_dt_changes_paper_metrics_by_less_than_one_percent"},
    "test_packaging.py": {"test_a_wheel_holds_the_linked_folders_as_files", "test_a_process_started_in_the_checkout_finds_the_subpackages"},
    "test_plugins.py": {"test_broken_and_conflicting_plugins_break_nothing_else",
                        "test_each_fault_fails_its_run_via_the_cli_naming_the_plugin",
                        "test_every_discovered_controller_passes_the_contract_kit",
                        "test_kit_passes_a_valid_class_and_checks_parameters", "test_kit_reports_each_violation",
                        "test_origin_of_path_and_module_specs", "test_out_of_tree_plugin_lists_and_runs_from_the_command_line",
                        "test_out_of_tree_plugin_passes_its_own_generated_tests", "test_real_pip_install",
                        "test_reset_or_configure_that_raises_fails_the_run", "test_the_generated_plugin_tunes_out_of_the_box"},
    "test_properties.py": {"test_from_dict_gives_a_scenario_or_an_input_error",
                           "test_indexes_give_a_leaderboard_or_an_input_error",
                           "test_load_scenario_reads_any_file_into_a_scenario_or_an_input_error"},
    "test_readme.py": {"test_readme_metrics_rows_match_a_fresh_run"},
    "test_reproduce.py": {"test_ctrl_c_keeps_the_finished_runs_and_removes_the_half_written_ones"},
    "test_slotine_li.py": {"test_cli_run_reports_metrics",
                           "test_ideal_case_lyapunov_function_does_not_rise_and_error_converges"},
    "test_suite.py": {"test_every_member_runs_briefly_with_pd"},
    "test_sweep.py": {"test_a_damaged_run_directory_is_redone_not_a_crash", "test_ctrl_c_keeps_finished_runs_and_resumes",
                      "test_dask_backend_local_cluster", "test_dask_sweep_survives_a_killed_worker_with_nothing_lost",
                      "test_failing_and_diverging_runs_are_isolated", "test_resume_skips_finished_runs_and_redoes_the_rest",
                      "test_sweep_file_with_grids_and_flags", "test_tune_writes_a_params_file_that_runs_accept",
                      "test_two_workers_give_the_identical_index"},
    "test_viewer.py": {"test_serve_web_serves_then_stops_its_whole_process_group"},
    # measured 1.5 s or more idle (pytest -m "not slow" --durations), added with issues 19, 21, 23, 24
    "test_mlp_policy.py": {"test_sb3_predict_is_the_numpy_network"},
    "test_nn_adaptive.py": {"test_weights_stay_bounded_under_the_e_modification", "test_without_the_e_modification_the_weights_drift_out_of_that_ball"},
    "test_repetitive.py": {"test_on_the_arm_it_learns_the_periodic_disturbance_and_not_the_incommensurate_one"},
    "test_rl_vector.py": {"test_stable_baselines3_make_vec_env_with_subproc_vec_env"},
    "test_runlog_race.py": {"test_state_file_is_never_seen_partly_written"},
    "test_sliding_mode.py": {"test_a_disturbance_above_the_stated_bound_breaks_the_reaching_guarantee", "test_s_reaches_the_boundary_layer_within_the_time_the_source_bounds"},
}
#: Module-scoped fixtures that run commands (seconds each): every test using one is `slow`, and they all
#: run in one xdist process (one xdist_group), so that the fixture is built once, not once per process.
SHARED_FIXTURES = {"reproduced": True, "reproduced_full": True, "board": True, "saved": True, "serial_sweep": True, "paper_run": True,
                   "cli_pd_paper": True, "one_run": True, "cli_run": True, "hostile_sweep": True, "small_sweep": True,
                   "good_index": True, "small_index": True, "plugin_env": True, "faults_site": True, "rrd": True,
                   "graph": False}  # graph: parses the source once (not slow, but built once)

def pytest_collection_modifyitems(config, items):
    used: set[tuple[str, str]] = set()
    files = set()
    for item in items:
        file = item.path.name
        files.add(file)
        name = getattr(item, "originalname", None) or item.name.split("[")[0]
        names = SLOW.get(file, ())
        slow = name in names or "*" in names
        if slow:
            used.add((file, "*" if "*" in names else name))
        # a test parametrized over fixture names (request.getfixturevalue) uses the one its parameter names
        params = getattr(getattr(item, "callspec", None), "params", {})
        named = [v for v in params.values() if isinstance(v, str) and v in SHARED_FIXTURES]
        for fx in named + list(getattr(item, "fixturenames", ())):
            if fx in SHARED_FIXTURES:
                item.add_marker(pytest.mark.xdist_group(f"{file}:{fx}"))
                slow = slow or SHARED_FIXTURES[fx]
                break
        if slow:
            item.add_marker(pytest.mark.slow)
    # names that match no test (renamed or deleted tests), among the files collected
    stale = [f"{f}::{n}" for f, names in SLOW.items() if f in files for n in names if (f, n) not in used]
    if stale and _ci() and not config.option.keyword and not config.option.markexpr:
        raise pytest.UsageError(f"CI=true: tests/conftest.py SLOW names tests that do not exist (renamed?): {stale}")


def _ci() -> bool:
    return os.environ.get("CI", "").lower() in ("1", "true", "yes")


def pytest_xdist_auto_num_workers(config):
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    return max(1, min(MAX_XDIST_WORKERS, cores))


def _skip_reason(report) -> str:
    longrepr = report.longrepr
    if isinstance(longrepr, tuple) and len(longrepr) == 3:
        return str(longrepr[2]).removeprefix("Skipped: ")
    return str(longrepr)


_skips: list[tuple[str, str]] = []


def pytest_runtest_logreport(report):
    """Every skip, collected in the process that reports (the xdist controller too)."""
    if report.skipped and not hasattr(report, "wasxfail"):
        _skips.append((report.nodeid, _skip_reason(report)))


def pytest_collectreport(report):
    """A module skipped as a whole (pytest.importorskip at import)."""
    if report.skipped:
        _skips.append((report.nodeid, _skip_reason(report)))


def pytest_sessionfinish(session, exitstatus):
    """With CI=true, a skip whose reason is not in ALLOWED_CI_SKIPS fails the session."""
    if not _ci() or hasattr(session.config, "workerinput"):
        return
    unexpected = [(n, r) for n, r in _skips if not any(allowed in r for allowed, _why in ALLOWED_CI_SKIPS)]
    if unexpected:
        tr = session.config.pluginmanager.get_plugin("terminalreporter")
        lines = ["CI=true: unexpected skips (tests/conftest.py ALLOWED_CI_SKIPS lists the expected ones):"]
        lines += [f"  {n}: {r}" for n, r in unexpected]
        if tr is not None:
            tr.ensure_newline()
            tr.write_sep("=", "CI=true: unexpected skips", red=True, bold=True)
            tr.write_line("\n".join(lines[1:]), red=True)
        else:
            print("\n".join(lines))
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


@pytest.fixture(autouse=True)
def _isolated_home(tmp_path_factory, monkeypatch):
    """rerun's CLI keeps analytics state in HOME; MuJoCo writes MUJOCO_LOG.TXT in the cwd."""
    home = tmp_path_factory.mktemp("home")
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.setenv("RERUN_ANALYTICS", "0")
    monkeypatch.chdir(home)


class ConstantTorque:
    """A controller that applies a fixed torque, for plant tests."""

    name = "constant"

    def __init__(self, tau):
        self.tau = np.asarray(tau, dtype=float)

    def configure(self, arm):
        self.arm = arm

    def reset(self, t, state):
        pass

    def update(self, t, dt, state, ref):
        return self.tau.copy()

    def telemetry(self):
        return {}


@pytest.fixture
def constant_torque():
    return ConstantTorque


@pytest.fixture(autouse=True)
def _fail_on_mujoco_warning():
    """menagerie's lesson: every MuJoCo warning fails the test that caused it.

    simulate() installs its own hook while it runs (a warning there is a divergence, reported in
    the result) and restores this one afterwards; direct mj_step/mj_forward calls land here.
    """
    import mujoco

    seen: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda text: seen.append(str(text).strip()))
    try:
        yield seen
    finally:
        mujoco.set_mju_user_warning(previous)
    assert not seen, f"MuJoCo warned during this test: {seen}"
