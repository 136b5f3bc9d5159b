"""``coopcarry plot`` and ``coopcarry compare``: figures written, numbers from the metrics."""

import json

import numpy as np
import pytest

from coopcarry.plotting import LoadedRun, comparison_rows

from ..conftest import run_cli


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("plots")
    for name, scenario in (("a", "exp2_proposed"), ("b", "exp2_constant")):
        res = run_cli("run", scenario, "--out", str(root / name))
        assert res.returncode == 0, res.stderr
    return root


def test_plot_writes_png_beside_the_log_and_svg_where_asked(runs, tmp_path):
    res = run_cli("plot", str(runs / "a"))
    assert res.returncode == 0, res.stderr
    png = runs / "a" / "plot.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    svg = tmp_path / "fig" / "a.svg"
    res = run_cli("plot", str(runs / "a" / "run.rrd"), "--out", str(svg))
    assert res.returncode == 0, res.stderr
    text = svg.read_text()
    # Every panel carries its unit (matplotlib's SVG names each text in a comment).
    labels = ("position [m]", "velocity [m/s]", "force [N]", "damping [N s/m]",
              "stiffness [N/m]", "simulation time [s]", "minimum jerk fitted to it")  # fmt: skip
    for label in labels:
        assert label in text, label


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--out", "x.jpg"], "x.jpg: a figure is written as .png, .svg, .pdf"),
        ([], "not a run folder (no run.rrd)"),
    ],
)
def test_plot_bad_input_is_one_line_and_exit_2(tmp_path, runs, args, needle):
    target = runs / "a" if args else tmp_path
    res = run_cli("plot", str(target), *args, cwd=tmp_path)
    assert res.returncode == 2 and needle in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.stderr
    assert not (tmp_path / "x.jpg").exists()


def test_the_fitted_curve_is_the_minimum_jerk_of_the_recorded_fit(runs):
    """At the fitted movement's midpoint the curve is at its start + A/2 with the peak speed
    1.875 A / D (the minimum-jerk profile's closed form), and NaN far from any movement."""
    run = LoadedRun(runs / "a")
    for m in run.metrics["movements"]:
        f = m["fit"]
        mid = np.array([f["onset_s"] + 0.5 * f["duration_s"]])
        x, v = run.fitted(mid)
        assert x[0] == pytest.approx(f["start_m"] + 0.5 * f["amplitude_m"], abs=1e-12)
        assert v[0] == pytest.approx(1.875 * f["amplitude_m"] / f["duration_s"], rel=1e-12)
    x, _ = run.fitted(np.array([0.1, 13.9]))  # before the first and after the last movement
    assert np.isnan(x).all()


def test_compare_prints_every_metric_and_its_difference_and_writes_the_overlay(runs, tmp_path):
    out = tmp_path / "cmp.png"
    res = run_cli("compare", str(runs / "a"), str(runs / "b"), "--out", str(out))
    assert res.returncode == 0, res.stderr
    assert out.read_bytes()[:4] == b"\x89PNG"
    a = json.loads((runs / "a" / "metrics.json").read_text())
    b = json.loads((runs / "b" / "metrics.json").read_text())
    lines = {" ".join(ln.split()[:2]): ln.split() for ln in res.stdout.splitlines()}
    key = "summary velocity_error_fitted_mean"
    va, vb, diff = (float(x) for x in lines[key][2:5])
    sa, sb = a["summary"]["velocity_error_fitted_mean"], b["summary"]["velocity_error_fitted_mean"]
    assert va == pytest.approx(sa, rel=1e-3) and vb == pytest.approx(sb, rel=1e-3)
    assert diff == pytest.approx(sb - sa, rel=1e-3)  # B - A, not A - B
    # Per movement: the fitted duration of movement 3 of both runs.
    row = next(ln for ln in res.stdout.splitlines() if ln.startswith("movement 3")
               and "fit.duration_s" in ln).split()  # fmt: skip
    d3a, d3b = a["movements"][2]["fit"]["duration_s"], b["movements"][2]["fit"]["duration_s"]
    assert float(row[4]) == pytest.approx(d3a, rel=1e-3)
    assert float(row[6]) == pytest.approx(d3b - d3a, rel=1e-3, abs=1e-6)


def test_comparison_rows_hold_every_numeric_summary_key_and_each_movement():
    class Fake:
        def __init__(self, summary, movements):
            self.metrics = {"summary": summary, "movements": movements}

    r1 = Fake({"x": 1.0, "flag": True, "name": "s"}, [{"sparc": -1.5, "fit": {"duration_s": 1.0}}])
    r2 = Fake({"x": 3.0, "y": 2}, [])
    rows = comparison_rows([r1, r2])
    assert ("summary", "x", [1.0, 3.0]) in rows and ("summary", "y", [None, 2]) in rows
    assert not any(k in ("flag", "name") for _, k, _ in rows)  # booleans and text: no rows
    assert ("movement 1", "sparc", [-1.5, None]) in rows
    assert ("movement 1", "fit.duration_s [s]", [1.0, None]) in rows
