"""coopcarry sweep: runs equal single runs, failures are reported, resuming runs only what is
missing, and the batch, process and Dask executors give the same summary.csv."""

import csv
import json
import os
import signal
import subprocess
import sys
import time

import pytest

import coopcarry

from ..conftest import ROOT, SCENARIOS, run_cli

# One short movement: a run takes a fraction of a second.
SHORT = [
    "--set",
    "duration_s=2.5",
    "--set",
    "plan.movements=[{to_m=0.1, duration_s=0.6, hold_s=0.6}]",
]
LAWS = 'robot.impedance.law=["proposed", "constant"]'


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "s"
    res = run_cli("sweep", "--grid", LAWS, "--seeds", "4", "--out", str(out), *SHORT)
    assert res.returncode == 0, res.stderr  # the default executor: batch
    return out, res


def test_a_sweep_writes_one_row_per_run_equal_to_the_run_alone(swept):
    out, res = swept
    rows = _rows(out / "summary.csv")
    assert [(r["robot.impedance.law"], r["seed"]) for r in rows] == [
        (law, str(seed)) for law in ("proposed", "constant") for seed in (1, 2, 3, 4)
    ]
    assert {r["status"] for r in rows} == {"complete"}
    for r in rows:
        run_dir = out / "runs" / r["id"]
        assert {p.name for p in run_dir.iterdir()} == {"run.rrd", "metrics.json", "scenario.toml"}
        alone = coopcarry.run(
            "exp2_proposed",
            overrides={"duration_s": 2.5, "plan.movements": [{"to_m": 0.1, "duration_s": 0.6,
                       "hold_s": 0.6}], "robot.impedance.law": r["robot.impedance.law"]},
            seed=int(r["seed"]),
        )  # fmt: skip
        s = alone.metrics["summary"]
        for key in ("velocity_error_fitted_mean", "velocity_rmse_vs_plan_mps", "sparc_mean"):
            assert float(r[key]) == s[key], key  # repr round-trips: bit-identical
    assert "ranking by velocity_error_fitted_mean" in res.stdout
    stats = _rows(out / "stats.csv")
    assert any(s["kind"] == "paired" and s["factor"] == "robot.impedance.law" for s in stats)


def test_ids_are_stable_and_point_ids_name_the_values(swept):
    out, _ = swept
    ids = [r["id"] for r in _rows(out / "summary.csv")]
    assert ids[0].startswith("law-proposed_seed-1_") and len(set(ids)) == 8


def test_a_rerun_skips_complete_runs_and_redoes_a_missing_one(swept):
    out, _ = swept
    rows = _rows(out / "summary.csv")
    victim = out / "runs" / rows[1]["id"]
    (victim / "metrics.json").unlink()
    kept = (out / "runs" / rows[0]["id"] / "run.rrd").stat().st_mtime_ns
    res = run_cli("sweep", "--grid", LAWS, "--seeds", "4", "--out", str(out), *SHORT)
    assert res.returncode == 0, res.stderr
    assert "8/8 runs complete (7 from an earlier sweep)" in res.stdout
    assert res.stderr.count("] complete ") == 1 and rows[1]["id"] in res.stderr
    assert (victim / "metrics.json").is_file()
    assert (out / "runs" / rows[0]["id"] / "run.rrd").stat().st_mtime_ns == kept
    assert _rows(out / "summary.csv") == rows


def test_a_rerun_with_other_settings_reruns_instead_of_reusing(swept, tmp_path):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(swept[0], out)
    other = [*SHORT, "--set", "sensor.force_noise_n=0.2"]
    res = run_cli("sweep", "--grid", LAWS, "--seeds", "4", "--out", str(out), *other)
    assert res.returncode == 0, res.stderr
    assert "8/8 runs complete (0 from an earlier sweep)" in res.stdout
    assert _rows(out / "summary.csv") != _rows(swept[0] / "summary.csv")


def test_a_broken_point_fails_alone_and_is_named(tmp_path):
    out = tmp_path / "s"
    res = run_cli("sweep", "--grid", 'human.subject=["s1", "nobody"]', "--logs", "none",
                  "--jobs", "2", "--out", str(out), *SHORT)  # fmt: skip
    assert res.returncode == 1
    rows = {r["human.subject"]: r for r in _rows(out / "summary.csv")}
    assert rows["s1"]["status"] == "complete" and rows["nobody"]["status"] == "failed"
    assert rows["nobody"]["reason"].startswith('grid value human.subject = "nobody": ')
    assert f"FAILED {rows['nobody']['id']}" in res.stdout
    assert "Traceback" not in res.stderr
    s1 = out / "runs" / rows["s1"]["id"]
    assert {p.name for p in s1.iterdir()} == {"metrics.json", "scenario.toml"}  # --logs none


def test_the_stability_map_flags_a_virtual_mass_too_small_for_the_grip(tmp_path):
    # With 0.05 kg of virtual mass the admittance loop through the compliant grip diverges
    # within 0.1 s (a fault); the bundled 1 kg is stable.  Both are on the map in stats.csv.
    # A hold of 1.5 s (the paper's 1-2 s): the object must rest by its end.
    hold = ["--set", "duration_s=3.5",
            "--set", "plan.movements=[{to_m=0.1, duration_s=0.6, hold_s=1.5}]"]  # fmt: skip
    out = tmp_path / "s"
    res = run_cli("sweep", "--grid", "robot.impedance.virtual_mass_kg=[0.05, 1.0]", "--grid",
                  LAWS, "--logs", "none", "--out", str(out), *hold)  # fmt: skip
    assert res.returncode == 1  # the diverging runs are failed points
    stab = {
        r["level"]: float(r["mean"]) for r in _rows(out / "stats.csv") if r["kind"] == "stability"
    }
    for law in ("proposed", "constant"):
        assert stab[f"robot.impedance.virtual_mass_kg=0.05, robot.impedance.law={law}"] == 0.0
        assert stab[f"robot.impedance.virtual_mass_kg=1.0, robot.impedance.law={law}"] == 1.0
    assert "UNSTABLE in 100 % of 1 runs: robot.impedance.virtual_mass_kg=0.05" in res.stdout


def test_bad_grid_syntax_is_bad_input(tmp_path):
    res = run_cli("sweep", "--grid", "robot.impedance.law=proposed", "--out", str(tmp_path / "s"))
    assert res.returncode == 2
    assert "--grid: robot.impedance.law: value must be a TOML array" in res.stderr
    assert not (tmp_path / "s").exists()


def test_an_interrupted_sweep_resumes_with_only_what_is_missing(tmp_path):
    out = tmp_path / "s"
    grid = 'robot.impedance.law=["proposed", "constant", "arbitrary"]'
    # 120 short runs (about 5 s of work): the signal lands while most are still to do, on a
    # loaded machine too (12 runs finished before the signal once and made the test flaky).
    n_runs = 3 * 40
    cmd = [sys.executable, "-m", "coopcarry", "sweep", "--grid", grid, "--seeds", "40",
           "--batch-size", "2", "--logs", "none", "--out", str(out), *SHORT]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}

    # SIGINT at its default, as under a terminal: a shell's background job inherits it ignored,
    # and an ignored Ctrl-C between two runs would (rightly) be ignored by the sweep too.
    def default_sigint() -> None:
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    proc = subprocess.Popen(
        cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True, preexec_fn=default_sigint,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(out.glob("runs/*/metrics.json"))) < 2:
        time.sleep(0.05)
    seen = len(list(out.glob("runs/*/metrics.json")))
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C reaches the whole process group
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1 and "sweep interrupted" in err, err[-2000:]
    done = len(list(out.glob("runs/*/metrics.json")))
    assert 2 <= seen <= done < n_runs  # nothing finished is lost, and the sweep did stop
    res = run_cli(*cmd[3:])
    assert res.returncode == 0, res.stderr
    assert f"{n_runs}/{n_runs} runs complete ({done} from an earlier sweep)" in res.stdout
    assert res.stderr.count("] complete ") == n_runs - done


def test_process_and_dask_on_loopback_give_the_same_summary_as_batch(swept, tmp_path):
    import distributed  # in the test extra: the Dask path is always tested

    out, _ = swept
    want = (out / "summary.csv").read_text()
    res = run_cli("sweep", "--grid", LAWS, "--seeds", "4", "--executor", "process", "--jobs", "2",
                  "--logs", "none", "--out", str(tmp_path / "p"), *SHORT)  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "p" / "summary.csv").read_text() == want
    import dask

    # Generous start-up timeouts: on a loaded shared machine two spawned workers can take more
    # than the default 30 s to connect (seen once in CI as a failed start and a leaked worker).
    timeouts = {
        "distributed.comm.timeouts.connect": "120s",
        "distributed.comm.timeouts.tcp": "120s",
    }
    with dask.config.set(timeouts), distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:  # fmt: skip
        res = run_cli("sweep", "--grid", LAWS, "--seeds", "4", "--executor", "dask",
                      "--scheduler", cluster.scheduler_address, "--out", str(tmp_path / "d"),
                      *SHORT)  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "d" / "summary.csv").read_text() == want
    assert json.loads(next((tmp_path / "d" / "runs").glob("*/metrics.json")).read_text())


def test_an_interrupt_is_recognised_in_the_fault_text_runs_really_give():
    """A stop signal that lands inside a batch ends its copies with a fault like 'run fault at
    sim_time 2.000 s: interrupted (SIGINT)'; the sweep must stop on it, not rerun the copies
    alone (which swallowed a Ctrl-C: the interrupted-sweep test above found it, 5 times in 8)."""
    from coopcarry.errors import RunFault
    from coopcarry.sweep import PointResult, _interrupted, _is_interrupt

    text = str(RunFault("interrupted (SIGINT)", 2.0))
    assert not text.startswith("interrupted")  # the shape the old check missed
    assert _is_interrupt(text) and _is_interrupt(str(RunFault("interrupted (SIGTERM)", 0.1)))
    assert not _is_interrupt(str(RunFault("FloatingPointError: diverged (unstable?)", 0.4)))
    assert _interrupted([PointResult("a", "failed", f"run failed: {text}")])
    assert not _interrupted([PointResult("a", "failed", "run failed: MuJoCo warning: ...")])


def test_a_sweep_of_repeated_trials_reports_and_ranks_each_trial(tmp_path):
    """Each trial's printed metrics are columns of summary.csv equal to the run's trials[k],
    and stats.csv ranks the levels on them like on the summary."""
    out = tmp_path / "tr"
    res = run_cli(
        "sweep", "exp2_load_adaptation",
        "--grid", 'human.leader.adaptation.model=["none","feedback_error"]',
        "--set", "human.leader.trials=2", "--set", "scene.object_added_mass_by_trial_kg=[4.0, 4.0]",
        "--logs", "none", "--out", str(out),
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    rows = list(csv.DictReader((out / "summary.csv").read_text().splitlines()))
    assert len(rows) == 2
    for row in rows:
        run = json.loads((out / "runs" / row["id"] / "metrics.json").read_text())
        for k in (1, 2):
            for key in ("velocity_error_fitted_mean", "velocity_rmse_vs_plan_mps"):
                assert float(row[f"trial{k}.{key}"]) == run["trials"][k - 1][key]
    learned = next(r for r in rows if r["human.leader.adaptation.model"] == "feedback_error")
    fixed = next(r for r in rows if r["human.leader.adaptation.model"] == "none")
    # trial 1 is the same with and without learning (nothing is learned yet); trial 2 is not
    assert (
        learned["trial1.velocity_error_fitted_mean"] == fixed["trial1.velocity_error_fitted_mean"]
    )
    assert float(learned["trial2.velocity_error_fitted_mean"]) < float(
        fixed["trial2.velocity_error_fitted_mean"]
    )
    stats = list(csv.DictReader((out / "stats.csv").read_text().splitlines()))
    ranked = {r["metric"] for r in stats if r["kind"] == "ranking"}
    assert {"trial1.velocity_error_fitted_mean", "trial2.velocity_error_fitted_mean"} <= ranked


def test_threads_get_staggered_groups_that_tile_the_points_in_order():
    """On threads the first round of groups is staggered (half a group, then a whole one on two
    threads), then whole groups; together they hold every point once, in the sweep's order, and
    a batch size caps them. One thread: plain groups of the batch size."""
    from coopcarry.sweep import staggered_groups

    tasks = list(range(64))
    for n, batch, want in ((2, 64, [8, 16, 16, 16, 8]), (2, 10, [5, 10, 10, 10, 10, 10, 9]),
                           (4, 64, [2, 4, 6, 8, 8, 8, 8, 8, 8, 4]), (1, 64, [64]),
                           (1, 20, [20, 20, 20, 4])):  # fmt: skip
        groups = staggered_groups(tasks, batch_size=batch, threads=n)
        assert [len(g) for g in groups] == want, (n, batch)
        assert [t for g in groups for t in g] == tasks
    assert [len(g) for g in staggered_groups(tasks[:3], batch_size=64, threads=2)] == [1, 1, 1]
    assert staggered_groups([], batch_size=64, threads=2) == []


@pytest.mark.parametrize(
    "args, where",
    [
        (["--grid", "robot.nosuch.key=[1, 2]"], "--grid: robot.nosuch: unknown key"),
        (["--grid", "robot.impedance.constant=[{damping_nspm=16.0}, {damping_nspm=30.0}]"],
         "--grid: robot.impedance.constant: is a table"),
        (["--grid", "robot.impedance.virtual_mass_kg=[1, 1.0]"],
         "--grid: robot.impedance.virtual_mass_kg: values must be distinct"),
        (["--grid", LAWS, "--pair", "nosuch.key"], "--pair: nosuch.key: is not a --grid key"),
        (["--seeds", "1000000000000000"], "--seeds: points: at most 1000000 points"),
        (["--executor", "dask"], "--executor: dask: needs --scheduler ADDRESS"),
        (["--executor", "dask", "--scheduler", "garbage"], "--scheduler: garbage: no Dask"),
    ],
)  # fmt: skip
def test_bad_sweep_input_is_one_line_and_leaves_nothing(tmp_path, args, where):
    out = tmp_path / "s"
    res = run_cli("sweep", *args, "--out", str(out), *SHORT)
    assert res.returncode == 2, res.stderr
    assert where in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert not out.exists()


def test_an_output_folder_that_cannot_be_one_is_refused_naming_out(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("")
    res = run_cli("sweep", "--out", str(afile), *SHORT)
    assert res.returncode == 2 and f"--out: {afile}: is a file" in res.stderr
    (tmp_path / "d" / "summary.csv").mkdir(parents=True)
    res = run_cli("sweep", "--out", str(tmp_path / "d"), *SHORT)
    assert res.returncode == 2 and "summary.csv: must be a file" in res.stderr
    assert list((tmp_path / "d").iterdir()) == [tmp_path / "d" / "summary.csv"]


def test_a_truncated_log_is_not_a_complete_run(tmp_path):
    out = tmp_path / "s"
    args = ("sweep", "--seeds", "2", "--out", str(out), *SHORT)
    assert run_cli(*args).returncode == 0
    log = next((out / "runs").glob("seed-1_*/run.rrd"))
    log.write_bytes(log.read_bytes()[: log.stat().st_size // 2])
    res = run_cli(*args)
    assert res.returncode == 0, res.stderr
    assert "2/2 runs complete (1 from an earlier sweep)" in res.stdout
    from coopcarry.rrd import read_run

    assert read_run(log).scenario_toml  # run again: whole, readable


def _sweep_api(out, seeds):
    from coopcarry.sweep import Sweep

    return Sweep(
        scenario=ROOT / "scenarios" / "exp2_proposed.toml",
        axes=[],
        seeds=seeds,
        out=out,
        logs=False,
        overrides={"duration_s": 2.5,
                   "plan.movements": [{"to_m": 0.1, "duration_s": 0.6, "hold_s": 0.6}]},
    )  # fmt: skip


def test_an_unfinished_sweep_leaves_no_statistics_of_an_earlier_one(tmp_path):
    out = tmp_path / "s"
    _sweep_api(out, [1, 2]).run(jobs=1)
    assert (out / "stats.csv").is_file()

    def stop(done, total, r):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _sweep_api(out, [1, 2, 3, 4]).run(jobs=1, batch_size=1, progress=stop)
    assert not (out / "stats.csv").exists()  # two old runs, one new: not the study's statistics
    rows = _rows(out / "summary.csv")
    assert [r["seed"] for r in rows] == ["1", "2", "3"]


def test_runs_that_finished_without_reporting_are_in_the_summary(tmp_path, monkeypatch):
    import coopcarry.sweep as sw

    def lose_results(groups, on_result, threads=1):  # finished on disk, results lost
        for g in groups:
            sw.run_group(g)
        raise KeyboardInterrupt

    monkeypatch.setattr(sw, "run_inline", lose_results)
    out = tmp_path / "s"
    with pytest.raises(KeyboardInterrupt):
        _sweep_api(out, [1, 2]).run(jobs=1)
    rows = _rows(out / "summary.csv")
    assert [(r["seed"], r["status"]) for r in rows] == [("1", "complete"), ("2", "complete")]
    assert float(rows[0]["velocity_error_fitted_mean"]) > 0.0


def _dies_on_seed_2(tasks):
    from coopcarry.sweep import PointResult

    if any(t.point.seed == 2 for t in tasks):
        os._exit(3)  # a worker killed, out of memory, or crashed in compiled code
    return [PointResult(t.point.id, "complete") for t in tasks]


def test_a_worker_process_that_dies_fails_its_own_points_only():
    from coopcarry.sweep import Point, Task, run_process

    tasks = [Task("x.toml", {}, Point(f"p{s}", {}, s), "/nonexistent", False) for s in range(1, 6)]
    got = {}
    run_process([[t] for t in tasks], 2, lambda r: got.__setitem__(r.id, r), work=_dies_on_seed_2)
    assert {k: r.status for k, r in got.items()} == {
        "p1": "complete", "p2": "failed", "p3": "complete", "p4": "complete", "p5": "complete"
    }  # fmt: skip
    assert "worker process died" in got["p2"].reason


def test_a_negative_grid_value_keeps_its_sign_in_the_id():
    from coopcarry.sweep import point_id

    assert point_id({"robot.impedance.virtual_mass_kg": -1.0}, 1).startswith(
        "virtual_mass_kg--1.0_"
    )
    # The readable part, not the whole id (whose hash differs anyway).
    assert point_id({"k": 1.0}, 1).rsplit("_", 1)[0] != point_id({"k": -1.0}, 1).rsplit("_", 1)[0]


def test_the_same_grid_in_another_order_resumes_and_renames(tmp_path):
    out = tmp_path / "s"
    mass = "robot.impedance.virtual_mass_kg=[1.0]"
    first = run_cli("sweep", "--grid", LAWS, "--grid", mass, "--logs", "none", "--out", str(out),
                    *SHORT)  # fmt: skip
    assert first.returncode == 0, first.stderr
    again = run_cli("sweep", "--grid", mass, "--grid", LAWS, "--logs", "none", "--out", str(out),
                    *SHORT)  # fmt: skip
    assert again.returncode == 0, again.stderr
    assert "2/2 runs complete (2 from an earlier sweep)" in again.stdout
    names = sorted(d.name for d in (out / "runs").iterdir())
    assert len(names) == 2 and all(n.startswith("virtual_mass_kg-1.0_law-") for n in names)
    assert [r["id"] for r in _rows(out / "summary.csv")] == [
        n for n in names if "proposed" in n
    ] + [n for n in names if "constant" in n]


def test_a_hash_two_points_share_renames_nothing(tmp_path):
    from coopcarry.sweep import Point, Sweep, point_id

    # Two values whose 8-hex hashes collide (found by search): neither folder may be moved.
    key = "robot.impedance.virtual_mass_kg"
    pts = [Point(point_id({key: v}, 1), {key: v}, 1) for v in (8.1956, 10.2864)]
    assert pts[0].id.rsplit("_", 1)[-1] == pts[1].id.rsplit("_", 1)[-1]
    scenario = ROOT / "scenarios" / "exp2_proposed.toml"
    sweep = Sweep(scenario=scenario, axes=[(key, [8.1956, 10.2864])], seeds=[1], out=tmp_path,
                  points=pts)  # fmt: skip
    # Only the stray folder: neither point's own folder exists to stop a rename by itself.
    stray = tmp_path / "runs" / f"other_seed-1_{pts[0].id.rsplit('_', 1)[-1]}"
    stray.mkdir(parents=True)
    sweep._adopt_reordered()
    assert stray.is_dir()
    assert not (tmp_path / "runs" / pts[0].id).exists()
    assert not (tmp_path / "runs" / pts[1].id).exists()


def test_the_subject_a_sweep_shares_comes_from_the_scenario_and_its_settings(tmp_path):
    """Sweep.fixed_subject: the scenario's subject, a --set one, none when it is a grid key."""
    from coopcarry.sweep import Sweep

    path = SCENARIOS / "exp2_proposed.toml"
    law = [("robot.impedance.law", ["proposed", "constant"])]
    assert Sweep(path, law, [1], tmp_path / "a").fixed_subject() == "s2"
    assert Sweep(path, law, [1], tmp_path / "b",
                 overrides={"human.subject": "random"}).fixed_subject() == "random"  # fmt: skip
    assert Sweep(path, [*law, ("human.subject", ["s1", "s3"])], [1],
                 tmp_path / "c").fixed_subject() is None  # fmt: skip
    perturbed = Sweep(SCENARIOS / "exp1_active_follower.toml", [], [1, 2], tmp_path / "d")
    assert perturbed._fixed("plan.perturbation.kind") == "multisine"
    rows = perturbed.statistics(perturbed.run())  # moved in its holds: no stability verdict
    assert not [r for r in rows if r["kind"] == "stability"]


def test_nested_equal_grid_values_are_one_value_and_long_ids_are_cut():
    """[0, 1] and [0.0, 1.0] are one grid value (as 1 and 1.0 are); a point of many long grid
    values gets a folder name a file system takes, still distinct by its digest."""
    from coopcarry.errors import ScenarioError
    from coopcarry.sweep import MAX_READABLE_ID, parse_grid, point_id

    with pytest.raises(ScenarioError, match="values must be distinct"):
        parse_grid("scene.object_added_mass_by_trial_kg=[[0, 1], [0.0, 1.0]]")
    assert parse_grid("k=[[0, 1], [0.0, 1.5]]")[1] == [[0, 1], [0.0, 1.5]]
    values = {f"robot.impedance.proposed.key_{i}": 0.0912345678901234 for i in range(10)}
    a, b = point_id(values, 1), point_id({**values, "robot.impedance.proposed.key_9": 0.5}, 1)
    assert len(a) < 200 and len(a.rsplit("_seed-", 1)[0]) <= MAX_READABLE_ID and a != b
    short = {"robot.impedance.law": "proposed"}
    assert point_id(short, 3) == f"law-proposed_seed-3_{point_id(short, 3)[-8:]}"


def test_the_python_sweep_refuses_bad_settings_before_writing(tmp_path):
    """As the command does: an unknown grid key, an unknown override and a sweep of no point
    raise ScenarioError and leave no folder (they ran every point to a failure and wrote a
    summary and statistics of nothing)."""
    from coopcarry.errors import ScenarioError
    from coopcarry.sweep import Sweep

    path = SCENARIOS / "exp2_proposed.toml"
    cases = [
        (dict(axes=[("robot.nope", [1, 2])], seeds=[1]), "axes: robot.nope"),
        (dict(axes=[], seeds=[1], overrides={"robot.nope": 1}), "robot.nope"),
        (dict(axes=[], seeds=[]), "at least one point"),
    ]
    for i, (kw, words) in enumerate(cases):
        out = tmp_path / f"s{i}"
        with pytest.raises(ScenarioError, match=words):
            Sweep(path, out=out, logs=False, **kw).run()
        assert not out.exists()


def test_the_shared_subject_reads_each_points_own_settings(tmp_path):
    """A study whose points set their own scenario keys (coopcarry reproduce: label grid keys,
    each point human.subject = "random") shares no named subject: reading only the scenario
    (its s2) made every paired comparison of reproduce's exp2/stats.csv n = 1."""
    from coopcarry.sweep import Point, PointResult, Sweep, point_id

    path = SCENARIOS / "exp2_proposed.toml"

    def points(subjects):
        out = []
        for law in ("proposed", "constant"):
            for seed, subject in enumerate(subjects, start=1):
                values = {"model": law}
                over = {"robot.impedance.law": law, "human.subject": subject}
                out.append(Point(point_id(values, seed), values, seed, over))
        return out

    study = Sweep(path, [("model", ["proposed", "constant"])], [1, 2, 3], tmp_path / "a",
                  points=points(["random"] * 3), pair_keys=())  # fmt: skip
    assert study.fixed_subject() == "random"
    results = [PointResult(p.id, "complete", "", {"velocity_error_fitted_mean": 0.01 * p.seed
                           + 0.001 * (p.values["model"] == "constant")}, 1.0)
               for p in study.points]  # fmt: skip
    paired = [r for r in study.statistics(results) if r["kind"] == "paired"]
    assert paired and all(r["n"] == 3 for r in paired)
    mixed = Sweep(path, [("model", ["proposed", "constant"])], [1, 2, 3], tmp_path / "b",
                  points=points(["s1", "s2", "s3"]), pair_keys=())  # fmt: skip
    assert mixed.fixed_subject() is None
    named = Sweep(path, [("model", ["proposed", "constant"])], [1, 2, 3], tmp_path / "c",
                  points=points(["s1"] * 3), pair_keys=())  # fmt: skip
    assert named.fixed_subject() == "s1"
