"""``coopcarry identify`` on testbed runs: what it takes from a recording, and its refusals.

The recording's reader (``coopcarry.rrd.read_signals``) is replaced by a dict of signals
written here, so each rule of :func:`read_run` is checked on values chosen by hand; reading a
real run end to end is in ``tests/integration/test_identify_runs.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from coopcarry import rrd
from coopcarry.errors import ScenarioError
from coopcarry.identification.io import (
    ENC,
    FORCE,
    MIN_SAMPLES,
    TRUTH,
    observed_trial,
    read_input,
    read_run,
)

N = 120
DT = 1e-3


def _signals(n: int = N) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    t = np.arange(n) * DT + 2.0  # a run's clock need not start at zero
    x = 0.3 + 0.01 * np.arange(n)  # encoder position [m], not starting at zero
    fh = 5.0 + np.arange(n, dtype=float)  # the hand's force on the handle [N]
    sig = {ENC: (t, x), FORCE: (t.copy(), fh)}
    for i, entity in enumerate(TRUTH.values()):
        sig[entity] = (t.copy(), np.full(n, 10.0 * (i + 1)))
    return sig


@pytest.fixture
def run_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """A run folder with a ``run.rrd`` whose signals are whatever the test puts in ``box``."""
    (tmp_path / "run.rrd").write_bytes(b"")
    box: dict[str, object] = {"signals": _signals()}

    def fake(path):  # type: ignore[no-untyped-def]
        box["path"] = Path(path)
        s = box["signals"]
        if isinstance(s, Exception):
            raise s
        return s

    monkeypatch.setattr(rrd, "read_signals", fake)
    return tmp_path, box


def test_the_observed_trial_is_the_encoder_and_the_next_ticks_force_negated() -> None:
    t = np.array([0.0, 0.001, 0.002, 0.003])
    x = np.array([0.5, 0.52, 0.55, 0.6])
    fh = np.array([1.0, 2.0, 4.0, 8.0])
    trial = observed_trial(t, x, fh)
    np.testing.assert_array_equal(trial.time_s, t)
    np.testing.assert_allclose(trial.position_m, [0.0, 0.02, 0.05, 0.1], atol=1e-15)
    # The force logged at tick i+1 is the reading of tick i's state; the last is held.
    np.testing.assert_array_equal(trial.force_n, [-2.0, -4.0, -8.0, -8.0])


def test_a_run_folder_gives_its_encoder_position_force_and_truth(run_dir) -> None:
    folder, box = run_dir
    rec = read_run(folder)
    assert box["path"] == folder / "run.rrd"
    assert rec.source == str(folder / "run.rrd")
    t, x = _signals()[ENC]
    np.testing.assert_array_equal(rec.trial.time_s, t)
    np.testing.assert_allclose(rec.trial.position_m, x - 0.3, atol=1e-12)
    np.testing.assert_array_equal(rec.trial.force_n[:3], [-6.0, -7.0, -8.0])
    assert rec.truth is not None
    assert set(rec.truth) == {"mass_kg", "damping_nspm", "stiffness_npm"}
    np.testing.assert_array_equal(rec.truth["mass_kg"], np.full(N, 10.0))
    np.testing.assert_array_equal(rec.truth["damping_nspm"], np.full(N, 20.0))
    np.testing.assert_array_equal(rec.truth["stiffness_npm"], np.full(N, 30.0))
    assert rec.notes == ()
    # The .rrd file itself, and read_input on either, read the same.
    assert read_run(folder / "run.rrd").source == rec.source
    assert read_input(folder).source == rec.source
    assert read_input(folder / "run.rrd").source == rec.source


@pytest.mark.parametrize(
    "spoil",
    [
        lambda s: s.pop(TRUTH["mass_kg"]),
        lambda s: s.__setitem__(TRUTH["damping_nspm"], (s[ENC][0][:-1], np.ones(N - 1))),
        lambda s: s[TRUTH["stiffness_npm"]][1].__setitem__(7, np.nan),
    ],
    ids=["one-missing", "other-length", "non-finite"],
)
def test_a_truth_that_is_incomplete_is_left_out_not_used(run_dir, spoil) -> None:
    folder, box = run_dir
    sig = _signals()
    spoil(sig)
    box["signals"] = sig
    rec = read_run(folder)
    assert rec.truth is None
    assert rec.trial.time_s.size == N  # the record itself is still read


def _message(folder: Path) -> str:
    with pytest.raises(ScenarioError) as exc:
        read_run(folder)
    return str(exc.value)


def test_a_missing_run_file_is_named(tmp_path: Path) -> None:
    msg = _message(tmp_path)
    assert str(tmp_path) in msg and "run.rrd" in msg and "no such file" in msg
    msg = _message(tmp_path / "elsewhere.rrd")
    assert "elsewhere.rrd" in msg and "no such file" in msg
    with pytest.raises(ScenarioError, match="no such file or run folder"):
        read_input(tmp_path / "nothing.csv")


def test_an_unreadable_recording_is_bad_input_naming_the_error(run_dir) -> None:
    folder, box = run_dir
    box["signals"] = ValueError("garbled chunk")
    msg = _message(folder)
    assert "not a readable .rrd (ValueError)" in msg and str(folder / "run.rrd") in msg


@pytest.mark.parametrize("entity", [ENC, FORCE])
def test_a_missing_signal_is_named(run_dir, entity: str) -> None:
    folder, box = run_dir
    sig = _signals()
    del sig[entity]
    box["signals"] = sig
    msg = _message(folder)
    assert entity in msg and "signal missing from the recording" in msg


def test_a_force_on_another_clock_is_refused(run_dir) -> None:
    folder, box = run_dir
    sig = _signals()
    t, f = sig[FORCE]
    sig[FORCE] = (t + 0.5 * DT, f)
    box["signals"] = sig
    assert "not sampled like the encoder position" in _message(folder)
    sig[FORCE] = (t[:-1], f[:-1])  # another length
    assert "not sampled like the encoder position" in _message(folder)


@pytest.mark.parametrize("entity", [ENC, FORCE])
def test_a_non_finite_sample_is_refused(run_dir, entity: str) -> None:
    folder, box = run_dir
    sig = _signals()
    sig[entity][1][50] = np.inf
    box["signals"] = sig
    msg = _message(folder)
    assert entity in msg and "contains non-finite values" in msg


def test_the_time_rules_of_a_run(run_dir) -> None:
    folder, box = run_dir
    box["signals"] = _signals(MIN_SAMPLES - 1)
    assert f"too short: {MIN_SAMPLES - 1} samples, need >= {MIN_SAMPLES}" in _message(folder)
    box["signals"] = _signals(MIN_SAMPLES)
    assert read_run(folder).trial.time_s.size == MIN_SAMPLES  # exactly the minimum is enough

    sig = _signals()
    t = sig[ENC][0]
    t[40] = t[39]  # a repeated time stamp: data row 41 (the header is row 1)
    sig[FORCE] = (t.copy(), sig[FORCE][1])
    box["signals"] = sig
    assert "must be strictly increasing (row 41 of the data)" in _message(folder)

    sig = _signals()
    t = sig[ENC][0]
    t[60:] += 0.2 * DT  # one step 1.2 ms long: data row 61
    sig[FORCE] = (t.copy(), sig[FORCE][1])
    box["signals"] = sig
    msg = _message(folder)
    assert "must be uniformly sampled (step 0.0012 s at data row 61" in msg
    assert f"mean {(t[-1] - t[0]) / (N - 1):.6g} s" in msg


def test_jitter_within_the_uniform_tolerance_is_accepted(run_dir) -> None:
    folder, box = run_dir
    sig = _signals()
    t = sig[ENC][0]
    t[60:] += 1e-7 * DT  # 1e-7 of a period: below the 1e-6 tolerance
    sig[FORCE] = (t.copy(), sig[FORCE][1])
    box["signals"] = sig
    assert read_run(folder).trial.time_s[60] == t[60]


# --- exact rules of the run input ------------------------------------------------------------


def _exact(fn, *args, **kw) -> tuple[str, str, str]:
    with pytest.raises(ScenarioError) as exc:
        fn(*args, **kw)
    return (exc.value.source, exc.value.key, exc.value.rule)


def test_each_refusal_of_a_run_names_the_file_the_signal_and_the_rule(run_dir) -> None:
    folder, box = run_dir
    src = str(folder / "run.rrd")
    assert _exact(read_run, folder / "x") == (
        str(folder / "x"),
        "run.rrd",
        "no such file (a run folder holds run.rrd)",
    )
    box["signals"] = ValueError("x")
    assert _exact(read_run, folder) == (src, "", "not a readable .rrd (ValueError)")
    sig = _signals()
    del sig[FORCE]
    box["signals"] = sig
    assert _exact(read_run, folder) == (src, FORCE, "signal missing from the recording")
    sig = _signals()
    sig[FORCE] = (sig[FORCE][0] + 1.0, sig[FORCE][1])
    box["signals"] = sig
    assert _exact(read_run, folder) == (src, FORCE, "not sampled like the encoder position")
    sig = _signals()
    sig[ENC][1][3] = np.nan
    box["signals"] = sig
    assert _exact(read_run, folder) == (src, ENC, "contains non-finite values")
    box["signals"] = _signals(50)
    assert _exact(read_run, folder) == (src, "time_s", "too short: 50 samples, need >= 100")
    sig = _signals()
    sig[ENC][0][9] = sig[ENC][0][8]
    sig[FORCE] = (sig[ENC][0].copy(), sig[FORCE][1])
    box["signals"] = sig
    assert _exact(read_run, folder) == (
        src,
        "time_s",
        "must be strictly increasing (row 10 of the data)",
    )
    sig = _signals()
    sig[ENC][0][30:] += 0.5 * DT
    sig[FORCE] = (sig[ENC][0].copy(), sig[FORCE][1])
    box["signals"] = sig
    source, key, rule = _exact(read_run, folder)
    assert (source, key) == (src, "time_s")
    assert rule.startswith("must be uniformly sampled (step 0.0015 s at data row 31, mean ")


def test_an_integer_truth_is_read_as_floats(run_dir) -> None:
    folder, box = run_dir
    sig = _signals()
    for entity in TRUTH.values():
        sig[entity] = (sig[entity][0], np.full(N, 3, dtype=np.int64))
    box["signals"] = sig
    rec = read_run(folder)
    assert rec.truth is not None and rec.truth["mass_kg"].dtype == np.float64


# --- CSV files, rule by rule ------------------------------------------------------------------


def _csv(tmp_path: Path, rows: list[str], name: str = "lab.csv", header: str = "") -> Path:
    p = tmp_path / name
    p.write_text((header or "time_s,position_m,force_n") + "\n" + "\n".join(rows) + "\n")
    return p


def _rows(n: int = 120, dt: float = 1e-3, sep: str = ",") -> list[str]:
    return [sep.join((f"{i * dt:.9g}", f"{0.001 * i:.9g}", f"{0.5 * i:.9g}")) for i in range(n)]


def test_csv_layout_rules_name_their_option(tmp_path: Path) -> None:
    from coopcarry.identification.io import CsvLayout, read_csv

    p = _csv(tmp_path, _rows())
    rule = "time unit s|ms|us, position unit m|mm|um"
    assert _exact(read_csv, p, CsvLayout(time_unit="h")) == (str(p), "unit", rule)
    assert _exact(read_csv, p, CsvLayout(position_unit="km")) == (str(p), "unit", rule)
    assert _exact(read_csv, p, CsvLayout(force_sign=2.0)) == (
        "--force-sign",
        "2.0",
        "must be +1 or -1",
    )


def test_csv_units_and_force_sign_are_applied(tmp_path: Path) -> None:
    from coopcarry.identification.io import CsvLayout, read_csv

    p = _csv(tmp_path, _rows(dt=1.0))  # 1 ms steps written in ms
    rec = read_csv(p, CsvLayout(time_unit="ms", position_unit="mm", force_sign=-1.0))
    np.testing.assert_allclose(rec.trial.time_s[:3], [0.0, 1e-3, 2e-3])
    np.testing.assert_allclose(rec.trial.position_m[:3], [0.0, 1e-6, 2e-6])
    np.testing.assert_allclose(rec.trial.force_n[:3], [-0.0, -0.5, -1.0])
    assert rec.source == str(p) and rec.notes == () and rec.truth is None
    p = _csv(tmp_path, _rows(dt=1000.0), name="us.csv")
    rec = read_csv(p, CsvLayout(time_unit="us"))
    np.testing.assert_allclose(rec.trial.time_s[:2], [0.0, 1e-3])


def test_csv_content_rules(tmp_path: Path) -> None:
    from coopcarry.identification.io import read_csv

    p = _csv(tmp_path, [], name="empty.csv", header="# only a comment")
    assert _exact(read_csv, p) == (
        str(p),
        "header",
        "empty file; need a header time_s,position_m,force_n",
    )
    p = _csv(tmp_path, _rows(), name="cols.csv", header="time_s,position_m")
    assert _exact(read_csv, p) == (
        str(p), "force_n",
        "missing column (the header has time_s, position_m; map other names with "
        "--columns time=...,position=...,force=...)",
    )  # fmt: skip
    rows = _rows()
    rows[4] = "0.004,abc,2.0"
    p = _csv(tmp_path, rows, name="text.csv")
    assert _exact(read_csv, p) == (str(p), "position_m", "line 6: 'abc' is not a finite number")
    rows = _rows()
    rows[4] = "0.004,0.004"  # a short row: the missing cell is empty
    p = _csv(tmp_path, rows, name="short_row.csv")
    assert _exact(read_csv, p) == (str(p), "force_n", "line 6: '' is not a finite number")
    p = _csv(tmp_path, _rows(99), name="short.csv")
    assert _exact(read_csv, p) == (str(p), "time_s", "too short: 99 samples, need >= 100")
    assert read_csv(_csv(tmp_path, _rows(100), name="hundred.csv")).trial.time_s.size == 100


def test_csv_columns_in_any_order_and_extra_columns(tmp_path: Path) -> None:
    from coopcarry.identification.io import read_csv

    rows = [f"{0.5 * i},x{i},{i * 1e-3},{0.001 * i + 0.2}" for i in range(120)]
    p = _csv(tmp_path, rows, header="force_n,note,time_s,position_m")
    rec = read_csv(p)
    np.testing.assert_allclose(rec.trial.force_n[:2], [0.0, 0.5])
    np.testing.assert_allclose(rec.trial.position_m[:2], [0.0, 0.001])  # from its first sample


def test_csv_delimiters_decimal_commas_comments_bom_and_line_endings(tmp_path: Path) -> None:
    from coopcarry.identification.io import read_csv

    rows = [f"{i * 1e-3:.3f};{0.001 * i:.4f};{0.5 * i:.1f}".replace(".", ",") for i in range(120)]
    text = "\ufefftime_s;position_m;force_n\r\n  # indented comment\r\n\r\n" + "\r\n".join(rows)
    p = tmp_path / "excel.csv"
    p.write_bytes(text.encode("utf-8"))
    rec = read_csv(p)
    np.testing.assert_allclose(rec.trial.time_s[:3], [0.0, 1e-3, 2e-3])
    np.testing.assert_allclose(rec.trial.force_n[:3], [0.0, 0.5, 1.0])
    tabbed = _csv(tmp_path, _rows(sep="\t"), name="tab.csv", header="time_s\tposition_m\tforce_n")
    np.testing.assert_allclose(read_csv(tabbed).trial.force_n[:2], [0.0, 0.5])
    # With commas between the columns a comma cannot be a decimal one: "1,5" is two cells.
    rows = _rows()
    rows[2] = '0.002,"0,5",1.0'
    p = _csv(tmp_path, rows, name="quoted.csv")
    assert _exact(read_csv, p) == (str(p), "position_m", "line 4: '0,5' is not a finite number")


def test_csv_time_rules_name_the_line(tmp_path: Path) -> None:
    from coopcarry.identification.io import read_csv

    rows = _rows()
    rows[10] = rows[9]  # the same time twice: data row 11, file line 13 (header, a comment)
    p = tmp_path / "dup.csv"
    p.write_text("time_s,position_m,force_n\n# comment\n" + "\n".join(rows) + "\n")
    assert _exact(read_csv, p) == (str(p), "time_s", "line 13: time must increase")
    p = _csv(tmp_path, _rows(dt=1e-7), name="fast.csv")  # 10 MHz: no unit makes it plausible
    assert _exact(read_csv, p) == (
        str(p),
        "time_s",
        "median step 1e-07 s is not a sampling rate of 20 Hz to 1 MHz",
    )
    p = _csv(tmp_path, _rows(dt=0.1), name="slow.csv")  # 10 Hz in s, or 10 kHz in ms
    assert _exact(read_csv, p)[2] == "looks like milliseconds: median step 0.1; pass --time-unit ms"
    p = _csv(tmp_path, _rows(dt=1.0), name="ms.csv")
    assert _exact(read_csv, p) == (
        str(p),
        "time_s",
        "looks like milliseconds: median step 1; pass --time-unit ms",
    )
    p = _csv(tmp_path, _rows(dt=1000.0), name="us.csv")
    assert _exact(read_csv, p) == (
        str(p),
        "time_s",
        "looks like microseconds: median step 1000; pass --time-unit us",
    )
    # Near the ends of the plausible range, 20 Hz and 1 MHz.
    assert read_csv(_csv(tmp_path, _rows(dt=0.04), name="25hz.csv")).trial.time_s.size == 120
    assert read_csv(_csv(tmp_path, _rows(dt=2e-6), name="500khz.csv")).trial.time_s.size == 120


def _stepped(steps: dict[int, float], n: int = 120) -> list[str]:
    t = np.arange(n) * 1e-3
    for i, extra in steps.items():
        t[i:] += extra
    return [f"{ti:.9g},{0.001 * k:.9g},{0.5 * k:.9g}" for k, ti in enumerate(t)]


def test_csv_jitter_and_gaps_are_resampled_with_a_note(tmp_path: Path) -> None:
    from coopcarry.identification.io import read_csv

    p = _csv(tmp_path, _stepped({50: 0.05e-3}), name="jitter.csv")
    rec = read_csv(p)
    assert rec.notes == (
        f"{p}: resampled to a uniform 1000 Hz grid (largest jitter 5 % of the period, "
        "0 dropped samples filled by linear interpolation)",
    )
    np.testing.assert_allclose(np.diff(rec.trial.time_s), 1e-3, rtol=1e-9)
    p = _csv(tmp_path, _stepped({50: 1e-3}), name="gap1.csv")  # one sample missing
    rec = read_csv(p)
    assert rec.notes[0].endswith("1 dropped sample filled by linear interpolation)")
    assert rec.trial.time_s.size == 121
    # The position at the filled sample is interpolated: 0.001 m per row, half-way.
    i = int(np.argmin(np.abs(rec.trial.time_s - 0.050)))
    assert rec.trial.position_m[i] == pytest.approx(0.0495)
    p = _csv(tmp_path, _stepped({50: 2e-3}), name="gap2.csv")
    assert read_csv(p).notes[0].endswith("2 dropped samples filled by linear interpolation)")
    p = _csv(tmp_path, _stepped({50: 3e-3}), name="gap3.csv")  # three missing: too many
    assert _exact(read_csv, p) == (
        str(p), "time_s",
        "line 52: step 0.004 s is neither the median period 0.001 s within 10% nor a gap of at "
        "most 2 dropped samples",
    )  # fmt: skip
    p = _csv(tmp_path, _stepped({50: 0.15e-3}), name="jitter15.csv")
    assert _exact(read_csv, p)[2].startswith("line 52: step 0.00115 s is neither")
    # Below the uniform-sampling tolerance nothing is resampled.
    p = _csv(tmp_path, _stepped({50: 1e-10}), name="tiny.csv")
    assert read_csv(p).notes == ()


def test_column_roles_parse_and_refuse() -> None:
    from coopcarry.identification.io import parse_columns

    assert parse_columns("time=t [s], force = F=x") == {"time": "t [s]", "force": "F=x"}
    rule = "must be ROLE=COLUMN with ROLE time, position or force"
    assert _exact(parse_columns, "speed=v") == ("--columns", "speed=v", rule)
    assert _exact(parse_columns, "time=t,position") == ("--columns", "position", rule)
    assert _exact(parse_columns, "time=") == ("--columns", "time=", rule)
    assert _exact(parse_columns, " , ") == ("--columns", " , ", rule)


def test_written_csv_columns(tmp_path: Path) -> None:
    from coopcarry.identification.io import write_csv

    p = tmp_path / "out.csv"
    write_csv(p, [("i", np.array([1, 2])), ("ok", np.array([True, False])),
                  ("x", np.array([1.0 / 3.0, np.nan]))])  # fmt: skip
    assert p.read_bytes() == b"i,ok,x\r\n1,True,0.3333333333\r\n2,False,nan\r\n"
    write_csv(p, [("x", np.array([0.5])), ("y", np.array([2.0, 3.0]))])  # the first sets n
    assert p.read_text().splitlines() == ["x,y", "0.5,2"]


def test_a_skew_longer_than_half_the_record_is_refused() -> None:
    from coopcarry.identification.errors import IdentificationError
    from coopcarry.identification.skew import deskewed
    from coopcarry.identification.trials import Trial

    t = np.arange(11) * 1e-3
    tr = Trial(t, np.arange(11.0), 100.0 + np.arange(11.0))
    assert deskewed(tr, 4).force_n[0] == 104.0  # 4 < 11 // 2 = 5
    assert deskewed(tr, -4).force_n[0] == 100.0 and deskewed(tr, -4).position_m[0] == 4.0
    assert deskewed(tr, 0) is tr
    with pytest.raises(IdentificationError) as exc:
        deskewed(tr, 5)
    assert str(exc.value) == "skew of 5 samples is too long for a 11-sample record"
    with pytest.raises(IdentificationError):
        deskewed(tr, -5)


def test_the_identification_refusals_word_for_word(tmp_path: Path) -> None:
    """Each refusal of the identification API, its whole message (a test that matches part
    of a message passes whatever surrounds it)."""
    from coopcarry.identification import (
        ForgettingFactor,
        KalmanFilter,
        NormalisedGradient,
        Trial,
        UnnormalisedGradient,
        arx_to_physical,
        paper_regressor,
        physical_to_arx,
    )
    from coopcarry.identification.grip import estimate_grip, lagged_force
    from coopcarry.identification.parametric import ProposedModelFit

    t = np.arange(600) * DT
    tr = Trial(t, 0.01 * np.sin(t), np.cos(t))
    no_skew = _refusal(lambda: estimate_grip([tr] * 4, np.full(4, 0.1), cutoff_hz=30.0,
                                            origins_m=np.zeros(4), skews=()))  # fmt: skip
    assert no_skew == "no skew to search"
    assert _refusal(lambda: estimate_grip([tr] * 4, np.full(4, 9.0), cutoff_hz=30.0,
                                         origins_m=np.zeros(4))) == (
        "no valid samples in the grip fit window"
    )  # fmt: skip
    assert _refusal(lambda: lagged_force(np.ones(5), sample_time_s=DT, time_constant_s=-0.001)) == (
        "grip time constant must be >= 0 s, got -0.001"
    )
    assert _refusal(lambda: paper_regressor(time_s=t[:10], position_m=t[:9], force_n=t[:10])) == (
        "time_s, position_m and force_n must be 1-D of equal length, got shapes (10,), (9,), (10,)"
    )
    from coopcarry.identification.regressor import central_derivatives

    assert _refusal(lambda: central_derivatives(np.zeros(2), sample_time_s=DT)) == (
        "need at least 3 samples to differentiate, got 2"
    )
    assert _refusal(lambda: central_derivatives(np.zeros((2, 5)), sample_time_s=DT)) == (
        "need at least 3 samples to differentiate, got 2"
    )
    assert _refusal(lambda: paper_regressor(time_s=t, position_m=t, force_n=t, decimation=0)) == (
        "decimation must be an integer >= 1, got 0"
    )
    assert _refusal(lambda: arx_to_physical(np.ones(2), sample_time_s=DT)) == (
        "theta_arx must have shape (..., 3), got (2,)"
    )
    assert _refusal(lambda: physical_to_arx(np.ones((2, 4)), sample_time_s=DT)) == (
        "theta_mck must have shape (..., 3), got (2, 4)"
    )
    assert _refusal(lambda: ForgettingFactor(theta0=[[1.0]])) == (
        "theta0 must be a finite 1-D array, got [[1.0]]"
    )
    assert (
        _refusal(lambda: ForgettingFactor(theta0=[])) == "theta0 must be a finite 1-D array, got []"
    )
    assert _refusal(lambda: ForgettingFactor(theta0=[1.0, np.nan])) == (
        "theta0 must be a finite 1-D array, got [1.0, nan]"
    )
    assert ForgettingFactor(theta0=[2.0]).theta.tolist() == [2.0]  # one parameter is allowed
    assert _refusal(lambda: ForgettingFactor(p0=np.ones((2, 2)))) == (
        "p0 must be a scalar or a finite (3, 3) matrix"
    )
    assert _refusal(lambda: ForgettingFactor(p0=np.full((3, 3), np.inf))) == (
        "p0 must be a scalar or a finite (3, 3) matrix"
    )
    asym = np.eye(3)
    asym[0, 1], asym[1, 0] = 1.0, 1.0 + 1e-9  # 1e-9 relative: within numpy's default
    # tolerances (1e-5 relative, 1e-8 absolute), not within the 1e-12 relative required
    assert _refusal(lambda: ForgettingFactor(p0=asym)) == "p0 must be symmetric"
    assert _refusal(lambda: KalmanFilter(-1.0)) == "drift must be >= 0, got -1.0"
    assert _refusal(lambda: NormalisedGradient(0.0)) == "gain must be > 0, got 0.0"
    assert _refusal(lambda: UnnormalisedGradient(-2.0)) == "gain must be > 0, got -2.0"
    fit = ProposedModelFit(1.0, 20.0, 5.0, 300.0, 30.0, 0.1, np.eye(6), np.ones(6), np.eye(6),
                           np.ones(6), 0.1, 100)  # fmt: skip
    assert _refusal(lambda: fit.schedule(duration_s=0.0)) == (
        "duration_s and sample_time_s must be > 0"
    )
    with pytest.raises(ScenarioError) as e:
        read_input(tmp_path / "nothing_here")
    assert str(e.value) == f"{tmp_path / 'nothing_here'}: INPUT: no such file or run folder"


def _refusal(call) -> str:  # type: ignore[no-untyped-def]
    from coopcarry.identification.errors import IdentificationError

    with pytest.raises(IdentificationError) as e:
        call()
    return str(e.value)


# A sample time whose tolerance is exact in binary: with T = 1e6 * 2**-30 s, the middle sample
# of (0, X_AT_TOLERANCE, 2T) sits exactly UNIFORM_SAMPLING_RTOL * T from its uniform place (as
# the rule computes it); one ulp further it does not.
T_EXACT = 1e6 * 2**-30
X_AT_TOLERANCE = 0.0009313235059380531


def test_the_sampling_rules_at_their_bounds_word_for_word() -> None:
    from coopcarry.identification.regressor import UNIFORM_SAMPLING_RTOL, sample_time

    t3 = np.array([0.0, X_AT_TOLERANCE, 2 * T_EXACT])
    assert abs(np.diff(t3)[0] - T_EXACT) == UNIFORM_SAMPLING_RTOL * T_EXACT  # the premise
    assert sample_time(t3) == T_EXACT  # at the tolerance: accepted
    t3[1] = np.nextafter(X_AT_TOLERANCE, 1.0)
    assert _refusal(lambda: sample_time(t3)).startswith("time_s must be uniformly sampled")
    assert sample_time([0.0, 0.25]) == 0.25  # two samples are enough
    assert _refusal(lambda: sample_time([0.0])) == (
        "time_s must be 1-D with >= 2 samples, got shape (1,)"
    )
    assert _refusal(lambda: sample_time(np.zeros((3, 2)))) == (
        "time_s must be 1-D with >= 2 samples, got shape (3, 2)"
    )
    assert _refusal(lambda: sample_time([1.0, 1.0, 1.0])) == "time_s must be strictly increasing"
    assert _refusal(lambda: sample_time([3.0, 2.0])) == "time_s must be strictly increasing"
    assert _refusal(lambda: sample_time([0.0, 1.0, 3.0])) == (
        "time_s must be uniformly sampled (spacing 1..2 s, mean 1.5 s)"
    )


def test_the_filter_rules_at_their_bounds_word_for_word() -> None:
    import scipy.signal

    from coopcarry.identification.regressor import lowpass

    x = np.sin(np.arange(16) * 0.3)
    # Nyquist 500 Hz at 1 ms; any cutoff strictly inside (0, 500) Hz and any order >= 1.
    for cutoff, order in ((0.5, 4), (499.0, 4), (30.0, 1)):
        sos = scipy.signal.butter(order, cutoff, fs=1000.0, output="sos")
        want = scipy.signal.sosfiltfilt(sos, x)
        np.testing.assert_allclose(
            lowpass(x, sample_time_s=DT, cutoff_hz=cutoff, order=order), want, rtol=1e-9, atol=1e-12
        )
    for cutoff in (0.0, -1.0, 500.0):
        assert _refusal(lambda c=cutoff: lowpass(x, sample_time_s=DT, cutoff_hz=c)) == (
            f"cutoff_hz must be in (0, 500) Hz (Nyquist), got {cutoff}"
        )
    assert _refusal(lambda: lowpass(x, sample_time_s=DT, cutoff_hz=30.0, order=0)) == (
        "filter order must be >= 1, got 0"
    )
    # scipy's default edge padding for order 4 (two sections): 3 * (2 * 2 + 1) = 15 samples,
    # which sosfiltfilt needs the signal to exceed: 16 samples filter, 15 do not.
    assert _refusal(lambda: lowpass(x[:15], sample_time_s=DT, cutoff_hz=30.0)) == (
        "signal too short for the filter: 15 samples, need > 15"
    )
    with pytest.raises(ValueError):  # the rule is scipy's own
        scipy.signal.sosfiltfilt(scipy.signal.butter(4, 30.0, fs=1000.0, output="sos"), x[:15])
    # order 1 is one section whose second numerator and denominator coefficients are zero (a
    # zero and a pole at the origin), which scipy takes off its padding: 3 * (2 + 1 - 1) = 6.
    short = scipy.signal.butter(1, 30.0, fs=1000.0, output="sos")
    assert lowpass(x[:7], sample_time_s=DT, cutoff_hz=30.0, order=1).shape == (7,)
    np.testing.assert_array_equal(
        lowpass(x[:7], sample_time_s=DT, cutoff_hz=30.0, order=1),
        scipy.signal.sosfiltfilt(short, x[:7]),
    )
    assert _refusal(lambda: lowpass(x[:6], sample_time_s=DT, cutoff_hz=30.0, order=1)) == (
        "signal too short for the filter: 6 samples, need > 6"
    )
    with pytest.raises(ValueError):
        scipy.signal.sosfiltfilt(short, x[:6])


def test_a_trial_stores_float_arrays_and_refuses_mismatched_ones_word_for_word() -> None:
    from coopcarry.identification.trials import Trial

    tr = Trial([0, 1, 2], [1, 2, 4], [0, 0, 5])  # integer lists
    for a, want in ((tr.time_s, [0.0, 1.0, 2.0]), (tr.position_m, [1.0, 2.0, 4.0]),
                    (tr.force_n, [0.0, 0.0, 5.0])):  # fmt: skip
        assert isinstance(a, np.ndarray) and a.dtype == np.float64 and a.tolist() == want
    for args, shapes in (
        (([0.0, 1.0, 2.0], [1.0, 2.0], [0.0, 0.0, 0.0]), "(3,), (2,), (3,)"),
        (([0.0, 1.0, 2.0], [1.0, 2.0, 3.0], [0.0, 0.0]), "(3,), (3,), (2,)"),
        ((np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((2, 2))), "(2, 2), (2, 2), (2, 2)"),
    ):
        assert _refusal(lambda a=args: Trial(*a)) == (
            f"Trial arrays must be 1-D of equal length, got shapes {shapes}"
        )


def test_the_alignment_rules_at_their_bounds_word_for_word() -> None:
    from coopcarry.identification.regressor import lowpass
    from coopcarry.identification.trials import Trial, align_trials, detect_onset

    assert _refusal(lambda: align_trials([])) == "need at least one trial"
    # Two sample times exactly the uniform tolerance apart are one sample time; an ulp more
    # apart they are two (16 intervals: the mean spacing is exact in binary).
    k = np.arange(17.0)
    slow = Trial(k * X_AT_TOLERANCE, np.zeros(17), np.zeros(17))
    base = Trial(k * T_EXACT, np.zeros(17), np.zeros(17))
    assert align_trials([base, slow], onsets_s=[0.0, 0.0], cutoff_hz=None).sample_time_s == T_EXACT
    slower = Trial(k * np.nextafter(X_AT_TOLERANCE, 1.0), np.zeros(17), np.zeros(17))
    assert _refusal(lambda: align_trials([base, slower], onsets_s=[0.0, 0.0], cutoff_hz=None)) == (
        f"trials must share one sample time, got {np.unique([T_EXACT, slower.sample_time_s])}"
    )
    other = Trial(np.arange(17.0) * 0.002, np.zeros(17), np.zeros(17))
    assert _refusal(lambda: align_trials([base, other], onsets_s=[0.0, 0.0])) == (
        f"trials must share one sample time, got {np.unique([T_EXACT, 0.002])}"
    )

    t = np.arange(400) * DT
    # a twitch of about 0.035 m/s peak speed (30 to 130 ms), rest, then a ramp from 0.2 s
    twitch = np.where((t > 0.03) & (t < 0.13), 1.1e-3 * np.sin(np.pi * (t - 0.03) / 0.1) ** 2, 0.0)
    moving = Trial(t, twitch + np.clip(t - 0.2, 0.0, None) ** 2, np.sin(7 * t))
    trials = [moving, Trial(t + 1.0, moving.position_m, moving.force_n)]
    # An onset may be the first sample or any time before the last, and comes out flat.
    al = align_trials(trials, onsets_s=np.array([[t[0]], [1.0 + t[-2] + 0.5 * DT]]))
    assert al.onsets_s.shape == (2,) and al.onsets_s.tolist() == [t[0], 1.0 + t[-2] + 0.5 * DT]
    assert al.time_since_onset_s.size == 400  # the longest trial after its onset
    assert np.isnan(al.force_n[1, 2:]).all() and np.isfinite(al.force_n[0]).all()
    for bad, i in (([t[-1], 1.0], 0), ([0.0, 1.0 - DT], 1), ([0.0, 1.0 + t[-1]], 1)):
        tr = trials[i]
        assert _refusal(lambda b=bad: align_trials(trials, onsets_s=b)) == (
            f"onset {bad[i]} s of trial {i} is outside its record "
            f"[{tr.time_s[0]}, {tr.time_s[-1]}] s"
        )
    assert _refusal(lambda: align_trials(trials, onsets_s=[0.1])) == "got 1 onsets for 2 trials"
    # Without onsets each trial's is detected, at the threshold given (default 0.02 m/s).
    for kw, thr in (({}, 0.02), ({"threshold_mps": 0.05}, 0.05)):
        got = align_trials(trials, **kw).onsets_s  # type: ignore[arg-type]
        assert got.tolist() == [detect_onset(tr, threshold_mps=thr) for tr in trials]
    assert (
        align_trials(trials).onsets_s[0]
        < 0.03
        < 0.19
        < align_trials(trials, threshold_mps=0.05).onsets_s[0]
    )
    # The force is filtered with the position's filter, of the order given.
    al2 = align_trials(trials[:1], onsets_s=[0.0], cutoff_hz=40.0, filter_order=2)
    f2 = lowpass(moving.force_n, sample_time_s=DT, cutoff_hz=40.0, order=2)
    np.testing.assert_allclose(al2.force_n[0], f2, rtol=0, atol=1e-12)
    assert not np.allclose(f2, lowpass(moving.force_n, sample_time_s=DT, cutoff_hz=40.0))


def test_a_given_onset_makes_the_record_one_movement_inside_its_bounds_word_for_word() -> None:
    from coopcarry.identification.pipeline import _segments
    from coopcarry.identification.segmentation import Movement
    from coopcarry.identification.trials import Trial

    t = np.arange(50) * DT + 1.0
    rec = Trial(t, np.zeros(50), np.zeros(50))
    for onset in (t[0], t[-2], t[-1] - 0.25 * DT):
        moves, ons = _segments(rec, float(onset))
        assert moves == [Movement(0, 50, 0, 50, 1)] and ons.tolist() == [onset]
    for onset in (t[-1], t[0] - DT):
        assert _refusal(lambda o=onset: _segments(rec, float(o))) == (
            f"onset {float(onset)} s is outside the record [{t[0]}, {t[-1]}] s"
        )


def test_a_run_sampled_exactly_at_the_uniform_tolerance_is_accepted(run_dir) -> None:
    """129 samples of T_EXACT (exact in binary, so the mean step is T_EXACT) with the second
    at X_AT_TOLERANCE: a step exactly UNIFORM_SAMPLING_RTOL * T off is within the rule; an
    ulp further is not."""
    folder, box = run_dir
    for x, ok in ((X_AT_TOLERANCE, True), (np.nextafter(X_AT_TOLERANCE, 1.0), False)):
        t = np.arange(129) * T_EXACT
        t[1] = x
        sig = _signals(129)
        box["signals"] = {k: (t.copy(), v) for k, (_, v) in sig.items()}
        if ok:
            assert read_run(folder).trial.time_s[1] == x
        else:
            assert _exact(read_run, folder)[2].startswith("must be uniformly sampled (step ")


def test_the_csv_sampling_range_includes_both_ends(tmp_path: Path) -> None:
    """20 Hz and 1 MHz exactly: a median step of 0.05 s or 1e-6 s is accepted (its middle step
    is exact in binary: 0.1 - 0.05 and 2e-6 - 1e-6), one ulp beyond is not; a median of 50 s
    read as seconds is 0.05 s in milliseconds, and says so."""
    from coopcarry.identification.io import _uniform

    def times(p: float, middle_p: float) -> np.ndarray:
        # 60 steps 2 % short, the exact middle step, 60 steps 2 % long: the median is exact
        before = middle_p - 0.98 * p * np.arange(60, 0, -1)
        after = 2 * middle_p + 1.02 * p * np.arange(1, 61)
        return np.concatenate([before, [middle_p, 2 * middle_p], after])

    for p in (0.05, 1e-6):
        t = times(p, p)
        assert np.median(np.diff(t)) == p
        grid, _, notes = _uniform("f.csv", "time_s", t, [t.copy()], list(range(t.size + 2)))
        assert grid[1] - grid[0] == pytest.approx(p) and len(notes) == 1  # resampled
    refusals = ((np.nextafter(0.05, 1.0), "looks like milliseconds"),
                (np.nextafter(1e-6, 0.0), "median step 1e-06 s is not a sampling"))  # fmt: skip
    for p, rule in refusals:
        t = times(p, p)  # (2x - x is x exactly for any x)
        assert np.median(np.diff(t)) == p
        with pytest.raises(ScenarioError) as e:
            _uniform("f.csv", "time_s", t, [t.copy()], list(range(t.size + 2)))
        assert e.value.rule.startswith(rule)
    t = np.array([50.0 * k for k in range(130)])
    assert 50.0 * 1e-3 == 0.05
    with pytest.raises(ScenarioError) as e:
        _uniform("f.csv", "time_s", t, [t.copy()], list(range(t.size + 2)))
    assert e.value.rule == "looks like milliseconds: median step 50; pass --time-unit ms"
