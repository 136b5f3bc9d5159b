"""Command line: ``coopcarry run | validate | list``.

Exit codes: 0 success; 2 bad input (one line on stderr naming the file, the key and the rule; no
traceback); 1 a run that failed (a clear message; the run folder keeps a verifiable ``run.rrd``
of everything up to the fault).  ``validate`` and ``list`` import neither mujoco nor rerun.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from ._resources import DEFAULT_SCENARIO, bundled_scenarios
from .errors import CoopCarryError, RunFault, ScenarioError

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_BAD_INPUT, f"coopcarry: error: {message} (see --help)\n")


def _resolve_scenario(arg: str | None) -> Path:
    """A scenario path, or the name of a bundled scenario (no argument: the default)."""
    if arg is None:
        return bundled_scenarios()[DEFAULT_SCENARIO]
    p = Path(arg)
    if p.exists() or p.suffix == ".toml" or "/" in arg:
        return p
    bundled = bundled_scenarios()
    if arg in bundled:
        return bundled[arg]
    raise ScenarioError(
        arg, "", f"no such file or bundled scenario (bundled: {', '.join(bundled)})"
    )


def _cmd_run(args: argparse.Namespace) -> int:
    from .scenario import load

    loaded = load(_resolve_scenario(args.scenario), overrides=args.set, seed=args.seed)
    from .runner import execute

    outcome = execute(loaded, Path(args.out))
    rrd = outcome.out_dir / "run.rrd"
    if outcome.fault is not None:
        print(f"coopcarry: run failed: {outcome.fault}", file=sys.stderr)
        print(f"coopcarry: the log up to the fault is in {rrd} (no metrics.json)", file=sys.stderr)
        return EXIT_FAILED
    assert outcome.metrics is not None
    s = outcome.metrics["summary"]
    sc = loaded.scenario
    print(
        f"{sc['name']} (seed {sc['seed']}, law {sc['robot']['impedance']['law']}, "
        f"{sc['plan']['leader']} leads): velocity_rmse_mps={s['velocity_rmse_mps']:.5f} "
        f"position_rmse_m={s['position_rmse_m']:.5f} in {outcome.wall_time_s:.2f} s wall"
    )
    print(f"wrote {rrd}, {outcome.out_dir / 'metrics.json'}, {outcome.out_dir / 'scenario.toml'}")
    return EXIT_OK


def _cmd_validate(args: argparse.Namespace) -> int:
    from .scenario import load

    status = EXIT_OK
    for f in args.files:
        try:
            ls = load(f)
        except ScenarioError as exc:
            print(f"coopcarry: {exc}", file=sys.stderr)
            status = EXIT_BAD_INPUT
        else:
            print(f"{f}: ok ({ls.scenario['name']})")
    return status


def _cmd_list(args: argparse.Namespace) -> int:
    from .scenario import read_toml

    for name, path in bundled_scenarios().items():
        desc = read_toml(path).get("description", "")
        mark = " (default)" if name == DEFAULT_SCENARIO else ""
        print(f"{name}{mark}: {desc}")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    """The ``coopcarry`` argument parser."""
    p = _Parser(prog="coopcarry", description=__doc__.splitlines()[0] if __doc__ else None)
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    r = sub.add_parser("run", help="simulate a scenario and write run.rrd, metrics.json")
    r.add_argument(
        "scenario", nargs="?", help=f"TOML file or bundled name (default: {DEFAULT_SCENARIO})"
    )
    r.add_argument("--out", required=True, help="run folder to write")
    r.add_argument("--seed", type=int, help="replace the scenario's seed")
    r.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario key (dotted path, TOML value; bare word = string)",
    )
    r.set_defaults(func=_cmd_run)
    v = sub.add_parser("validate", help="check scenario files against the schema")
    v.add_argument("files", nargs="+")
    v.set_defaults(func=_cmd_validate)
    sub.add_parser("list", help="list the bundled scenarios").set_defaults(func=_cmd_list)
    from . import identify_cli

    identify_cli.add_parser(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``coopcarry`` console script; returns the exit code."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ScenarioError, FileNotFoundError) as exc:
        print(f"coopcarry: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except RunFault as exc:
        print(f"coopcarry: run failed: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except CoopCarryError as exc:  # SceneError and other input problems
        print(f"coopcarry: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("coopcarry: interrupted", file=sys.stderr)
        return EXIT_FAILED
