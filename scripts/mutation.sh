#!/usr/bin/env bash
# Mutation testing of the pure cores with mutmut 3 (not in CI: hours of CPU for all groups).
#
#   scripts/mutation.sh                 # every group
#   scripts/mutation.sh gate admittance # some groups
#   JOBS=2 scripts/mutation.sh gate     # parallel mutants (default 1: leaves a core free)
#   RETEST=1 scripts/mutation.sh gate   # after adding tests: re-test only the mutants not killed
#   RETEST=1 MUTANTS="x_lowpass x_sample_time" scripts/mutation.sh identification  # only those
#
# Each group mutates some modules and runs only the tests written for them (unit tests, the
# property tests, and integration tests that exercise the module directly). The golden-baseline
# regression tests (tests/regression) never run here: a kill must come from a test that checks
# the behaviour, not from a baseline whose remedy (--write-baseline) would approve the mutant.
#
# Each group works in its own copy of the checkout, .mutation/GROUP/ (git-ignored), where mutmut
# keeps its results: stop at any time and run again to go on; a group whose source or tests
# changed since is re-tested where mutmut sees the change; a change to its tests starts it afresh,
# unless RETEST=1: then the kills stand and every mutant not killed (survived, no tests, timed
# out) is tested again against the current tests (sound when tests were only added or made
# stricter, as when answering survivors; a weakened test needs the full run). Adding a test FILE
# to a group's list changes mutmut's configuration, which resets every result: the group then
# runs in full, RETEST or not. Results: .mutation/GROUP/results.txt
# (every mutant not killed, with its status) and the summary printed at the end
# (scripts/mutation_report.py), which docs/testing.md reports.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
jobs=${JOBS:-1}
# A tenth of the property tests' examples per mutant (tests/unit/test_properties.py).
export COOPCARRY_PROPERTY_SCALE=${COOPCARRY_PROPERTY_SCALE:-0.1}
# The CLI tests call coopcarry.cli.main in the test process, where the mutants are (tests/conftest.py).
export COOPCARRY_TEST_CLI_IN_PROCESS=1

# group | modules (globs under src/) | tests ("!NODE" deselects one: the end-to-end identify tests
# of several seconds each, which would make the group take days; direct tests must kill instead)
read -r -d '' GROUPS_TABLE <<'EOF' || true
trajectory|src/coopcarry/trajectory.py|tests/unit/test_trajectory.py tests/unit/test_metrics.py
impedance|src/coopcarry/impedance.py src/coopcarry/comparison_laws.py|tests/unit/test_impedance.py tests/unit/test_comparison_laws.py tests/unit/test_controller.py tests/unit/test_scenario.py tests/unit/test_properties.py::test_any_accepted_impedance_gives_finite_commands_within_the_envelope
admittance|src/coopcarry/admittance.py src/coopcarry/controller.py|tests/unit/test_admittance.py tests/unit/test_controller.py tests/unit/test_safety.py tests/unit/test_properties.py::test_any_accepted_impedance_gives_finite_commands_within_the_envelope tests/unit/test_properties.py::test_rk4_growth_predicts_what_stepping_the_admittance_does tests/unit/test_properties.py::test_the_scenario_refuses_an_impedance_its_admittance_cannot_integrate
human|src/coopcarry/human.py|tests/unit/test_human.py tests/integration/test_humans.py
metrics|src/coopcarry/metrics.py src/coopcarry/minjerk_fit.py src/coopcarry/smoothness.py|tests/unit/test_metrics.py tests/unit/test_movement_measures.py
scenario|src/coopcarry/scenario.py|tests/unit/test_scenario.py tests/unit/test_scenario_messages.py tests/unit/test_properties.py::test_a_mutated_leaf_validates_or_names_its_key_in_one_line tests/unit/test_properties.py::test_validate_on_an_edited_file_exits_0_or_2_with_one_line tests/unit/test_properties.py::test_the_leaf_generator_reaches_both_outcomes tests/unit/test_properties.py::test_the_scenario_refuses_an_impedance_its_admittance_cannot_integrate
gate|src/coopcarry/gate.py|tests/unit/test_gate.py
safety|src/coopcarry/safety.py src/coopcarry/faults.py|tests/unit/test_safety.py tests/unit/test_fault_monitor.py tests/integration/test_faults.py tests/integration/test_envelope.py
stats|src/coopcarry/stats.py src/coopcarry/interaction.py|tests/unit/test_stats.py tests/unit/test_metrics.py tests/unit/test_movement_measures.py
stability|src/coopcarry/coupled_loop.py|tests/unit/test_coupled_loop.py tests/integration/test_stability.py !tests/integration/test_stability.py::test_cli_writes_the_map_and_gates_on_it !tests/integration/test_stability.py::test_cli_refuses_an_output_in_a_missing_folder_before_writing_anything !tests/integration/test_stability.py::test_cli_margins_say_when_there_is_no_margin !tests/integration/test_stability.py::test_cli_refuses_a_scenario_it_does_not_cover_in_one_line !tests/integration/test_stability.py::test_the_python_api_predicts_as_the_command_does !tests/integration/test_stability.py::test_cli_draws_the_map_of_two_numeric_axes !tests/integration/test_stability.py::test_cli_refuses_a_map_it_cannot_draw_before_any_work !tests/integration/test_stability.py::test_cli_margins_add_two_columns
identification|src/coopcarry/identification/*.py|tests/unit/test_identification_regressor.py tests/unit/test_identification_recursive.py tests/unit/test_identification_ensemble.py tests/unit/test_identification_grip.py tests/unit/test_identify_csv.py tests/unit/test_identification_artefact.py tests/unit/test_identification_scoring.py tests/unit/test_identification_inputs.py tests/unit/test_identification_segmentation.py tests/unit/test_identification_pipeline.py tests/unit/test_identification_bandwidth.py !tests/unit/test_identify_csv.py::test_a_sign_flipped_force_is_flagged_and_its_proposed_table_refused !tests/unit/test_identify_csv.py::test_ensemble_with_detected_onsets_on_perturbed_analytic_trials !tests/unit/test_identify_csv.py::test_given_skew_and_rigid_grip_are_used_and_reported !tests/unit/test_identify_csv.py::test_ensemble_with_given_onset_on_paper_protocol_trials
EOF

want=("$@")
selected=()
while IFS='|' read -r name modules tests; do
  [ -z "$name" ] && continue
  if [ ${#want[@]} -eq 0 ] || printf '%s\n' "${want[@]}" | grep -qx "$name"; then
    selected+=("$name|$modules|$tests")
  fi
done <<< "$GROUPS_TABLE"
if [ ${#selected[@]} -eq 0 ]; then
  echo "mutation.sh: no such group: ${want[*]} (groups: $(cut -d'|' -f1 <<< "$GROUPS_TABLE" | tr '\n' ' '))" >&2
  exit 2
fi

for entry in "${selected[@]}"; do
  IFS='|' read -r name modules tests <<< "$entry"
  work="$root/.mutation/$name"
  mkdir -p "$work"
  # The checkout as committed or edited now, without mutmut's own state (kept between runs).
  find "$work" -mindepth 1 -maxdepth 1 ! -name mutants ! -name tests.sha -exec rm -rf {} +
  tar -C "$root" --exclude ./.git --exclude ./.mutation --exclude ./mutants \
    --exclude '__pycache__' --exclude ./.venv --exclude ./venv -cf - . | tar -C "$work" -xf -
  python - "$work/pyproject.toml" "$modules" "$tests" <<'PY'
import sys, tomllib
path, modules, tests = sys.argv[1], sys.argv[2].split(), sys.argv[3].split()
deselect = [a for t in tests if t.startswith("!") for a in ("--deselect", t[1:])]
tests = [t for t in tests if not t.startswith("!")]
text = open(path).read()
assert "[tool.mutmut]" not in text
q = lambda xs: "[" + ", ".join(f'"{x}"' for x in xs) + "]"
text += f"""
[tool.mutmut]
source_paths = ["src/"]
only_mutate = {q(modules)}
also_copy = ["models/", "scenarios/"]
pytest_add_cli_args_test_selection = {q(tests)}
pytest_add_cli_args = {q(["-p", "no:cacheprovider", "-q", *deselect])}
"""
tomllib.loads(text)
open(path, "w").write(text)
PY
  # mutmut re-tests a mutant when its function changed, not when the tests did: a change to
  # the group's tests (or the test helpers) starts the group afresh.
  # (A test may be named by its node id, FILE::TEST: the stamp covers the whole file.)
  files=$(printf '%s\n' $tests | sed 's/::.*//; s/^!//' | sort -u)
  stamp=$(cd "$root" && cat $files tests/conftest.py tests/__init__.py | sha256sum | cut -c1-16)
  # So does a run stopped while mutmut was writing its copy (no mutants/.generated: the copy
  # may be half-written; the results of the mutants tested survive a stop after that).
  retest=()
  if [ "${RETEST:-0}" = 1 ] && [ -e "$work/mutants/.generated" ]; then
    echo "$stamp" > "$work/tests.sha"
    # Every mutant not killed, by name (mutmut re-runs named mutants whatever their result).
    mapfile -t retest < <(cd "$work" && mutmut results 2>/dev/null | sed -n 's/^ *\([^ :]*__mutmut_[0-9]*\): .*/\1/p')
    # MUTANTS="a b ..." narrows the re-test to those of them whose name contains a word given
    # (a function's mutmut name, or one mutant's): the quick way to check new tests against
    # the survivors they were written for.
    if [ -n "${MUTANTS:-}" ]; then
      mapfile -t retest < <(printf '%s\n' "${retest[@]}" | grep -F -e "${MUTANTS// /$'\n'}" || true)
    fi
    echo "== $name: re-testing ${#retest[@]} mutants not killed" >&2
    [ ${#retest[@]} -eq 0 ] && continue
  elif [ "$(cat "$work/tests.sha" 2>/dev/null)" != "$stamp" ] || [ ! -e "$work/mutants/.generated" ]; then
    rm -rf "$work/mutants"
    echo "$stamp" > "$work/tests.sha"
  fi
  echo "== mutation group $name: $modules" >&2
  (cd "$work" || exit 1
   mutmut run --max-children "$jobs" "${retest[@]}" > run.log 2>&1 &
   pid=$!
   # mutmut has written its copy once it starts the stats run.
   while kill -0 "$pid" 2>/dev/null && ! grep -q "Running stats" run.log 2>/dev/null; do sleep 1; done
   if grep -q "Running stats" run.log; then touch mutants/.generated; fi
   wait "$pid") || {
    echo "mutation.sh: mutmut failed for $name (see $work/run.log)" >&2; tail -20 "$work/run.log" >&2; exit 1; }
  (cd "$work" && mutmut results --all true > results-all.txt 2>&1 && mutmut results > results.txt 2>&1)
done
python scripts/mutation_report.py
