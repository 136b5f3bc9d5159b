"""Scenario files: strict, typed TOML schema with defaults, ``--set`` overrides, resolution.

A scenario holds one experiment (MJCF holds the physical world, Python the laws).  Loading is
strict: unknown keys, wrong types, NaN/inf and out-of-range values are rejected with
``FILE: key.path: rule`` (:class:`~coopcarry.errors.ScenarioError`).  The schema is
:data:`SCHEMA`; scenarios/README.md documents every key.

This module imports neither mujoco nor rerun, so ``coopcarry validate`` and ``list`` are fast.
"""

from __future__ import annotations

import copy
import hashlib
import math
import re
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import ScenarioError
from .trajectory import MovementPlan

Scenario = dict[str, Any]
"""A resolved scenario: nested dicts of validated values with every default filled in."""


@dataclass(frozen=True)
class Field:
    """One scalar or list key of the schema.

    Attributes:
        kind: ``"float"``, ``"int"``, ``"str"``, ``"bool"`` or ``"floats"`` (list of numbers).
        default: Default value; ``REQUIRED`` when the key must be given.
        choices: Allowed values for strings.
        check: ``(value) -> error message or None`` for range rules.
    """

    kind: str
    default: Any
    choices: tuple[str, ...] = ()
    check: Callable[[Any], str | None] | None = None
    doc: str = ""


@dataclass(frozen=True)
class TableList:
    """An array of tables (``[[...]]`` or a list of inline tables), each following ``schema``."""

    schema: Mapping[str, Any]
    min_len: int = 0
    doc: str = ""


REQUIRED = object()


def _range(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False) -> Any:
    def check(v: Any) -> str | None:
        values = v if isinstance(v, list) else [v]
        for x in values:
            if lo is not None and (x <= lo if lo_open else x < lo):
                return f"must be {'>' if lo_open else '>='} {lo:g}, got {x!r}"
            if hi is not None and x > hi:
                return f"must be <= {hi:g}, got {x!r}"
        return None

    return check


def _f(
    default: Any,
    lo: float | None = None,
    hi: float | None = None,
    *,
    open_lo: bool = False,
    doc: str = "",
) -> Field:
    return Field("float", default, check=_range(lo, hi, lo_open=open_lo), doc=doc)


_SCHEDULE = {
    "shape": Field("str", "exponential", choices=("exponential", "linear", "table")),
    "c0_nspm": _f(100.0, 0.0),
    "c_inf_nspm": _f(16.0, 0.0),
    "k0_npm": _f(0.0, 0.0),
    "k_inf_npm": _f(0.0, 0.0),
    "tau_s": _f(0.09, 0.0, open_lo=True),
    "ramp_s": _f(0.2, 0.0, open_lo=True),
    "time_s": Field("floats", [], check=_range(0.0)),
    "damping_nspm": Field("floats", [], check=_range(0.0)),
    "stiffness_npm": Field("floats", [], check=_range(0.0)),
}

_SUBJECT_FIELDS = (
    "hand_mass_kg",
    "stiffness_npm",
    "damping_nspm",
    "activation_tau_s",
    "max_force_n",
    "motor_noise_n",
    "reaction_delay_s",
    "follower_c0_nspm",
    "follower_c_inf_nspm",
    "follower_k0_npm",
    "follower_k_inf_npm",
    "follower_tau_s",
)

SCHEMA: dict[str, Any] = {
    "name": Field("str", REQUIRED),
    "description": Field("str", ""),
    "seed": Field("int", REQUIRED, check=_range(0, 2**63 - 1)),
    "duration_s": _f(REQUIRED, 0.0, 600.0, open_lo=True),
    "scene": {
        "model": Field("str", "carry.xml"),
        "object_mass_kg": _f(2.0, 0.0, 50.0),
        "grip_stiffness_npm": _f(3000.0, 0.0, 1e6, open_lo=True),
        "grip_damping_nspm": _f(30.0, 0.0, 1e4),
    },
    "plan": {
        "leader": Field("str", REQUIRED, choices=("human", "robot")),
        "start_s": _f(1.0, 0.0),
        "start_m": _f(0.0, -0.3, 0.3),
        "movements": TableList(
            {
                "to_m": _f(REQUIRED, -0.35, 0.35),
                "duration_s": _f(REQUIRED, 0.05, 10.0),
                "hold_s": _f(1.5, 0.0, 60.0),
            },
            min_len=1,
        ),
        "perturbation": {
            "kind": Field("str", "none", choices=("none", "multisine", "prbs")),
            "rms_m": _f(0.001, 0.0, 0.01),
            "band_hz": Field("floats", [2.0, 15.0], check=_range(0.0, 200.0, lo_open=True)),
            "n_components": Field("int", 8, check=_range(1, 200)),
        },
    },
    "robot": {
        "control_period_s": _f(0.001, 0.0, 0.1, open_lo=True),
        "impedance": {
            "law": Field("str", "proposed", choices=("constant", "proposed", "arbitrary")),
            "virtual_mass_kg": _f(1.0, 0.0, 100.0),
            "rest": {"damping_nspm": _f(100.0, 0.0, open_lo=True), "stiffness_npm": _f(0.0, 0.0)},
            "constant": {
                "damping_nspm": _f(16.0, 0.0, open_lo=True),
                "stiffness_npm": _f(0.0, 0.0),
            },
            "proposed": dict(_SCHEDULE),
            "arbitrary": {
                **_SCHEDULE,
                "shape": Field("str", "linear", choices=("exponential", "linear", "table")),
            },
        },
        "onset": {
            "mode": Field("str", "either", choices=("force", "velocity", "either", "both")),
            "force_threshold_n": _f(1.0, 0.0, open_lo=True),
            "velocity_threshold_mps": _f(0.01, 0.0, open_lo=True),
        },
        "end": {
            "velocity_threshold_mps": _f(0.005, 0.0, open_lo=True),
            "force_threshold_n": _f(0.5, 0.0, open_lo=True),
            "hold_s": _f(0.1, 0.0),
            "min_duration_s": _f(0.2, 0.0),
        },
    },
    "human": {
        "subject": Field("str", "s1", choices=("s1", "s2", "s3", "random")),
        "arm": {
            **{name: _f(None, 0.0) for name in _SUBJECT_FIELDS},
            "hand_mass_kg": _f(None, 0.1, 10.0),  # [L] 0.5-2.5 kg; MuJoCo needs a real mass
        },
        "follower": {
            "onset_velocity_mps": _f(0.005, 0.0, open_lo=True),
            "end_hold_s": _f(0.2, 0.0),
            "rest_origin_tau_s": _f(0.2, 0.0),
            "felt_lowpass_hz": _f(0.0, 0.0, 500.0),
        },
        "feedforward": {
            "model": Field("str", "none", choices=("none", "constant", "robot_law")),
            "mass_kg": _f(0.0, 0.0),
            "damping_nspm": _f(0.0, 0.0),
        },
    },
    "sensor": {
        "force_noise_n": _f(0.0, 0.0, 100.0),
        "force_bias_n": _f(0.0, -100.0, 100.0),
        "lowpass_hz": _f(0.0, 0.0, 500.0),
        "handle_mass_compensation_kg": _f(0.3, 0.0, 10.0),
        "position_resolution_m": _f(0.0, 0.0, 0.01),
    },
    "log": {
        "chunk_steps": Field("int", 1000, check=_range(1, 1_000_000)),
        "world_rate_hz": _f(50.0, 0.0, 1000.0, open_lo=True),
    },
}


def _type_name(kind: str) -> str:
    return {
        "float": "a number",
        "int": "an integer",
        "str": "a string",
        "bool": "true or false",
        "floats": "a list of numbers",
    }[kind]


def _coerce(src: str, key: str, spec: Field, value: Any) -> Any:
    kind = spec.kind
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ScenarioError(src, key, f"must be {_type_name(kind)}, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ScenarioError(src, key, f"must be finite, got {value!r}")
    elif kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(src, key, f"must be {_type_name(kind)}, got {value!r}")
    elif kind == "str":
        if not isinstance(value, str):
            raise ScenarioError(src, key, f"must be {_type_name(kind)}, got {value!r}")
        if spec.choices and value not in spec.choices:
            raise ScenarioError(
                src, key, f"must be one of {', '.join(spec.choices)}; got {value!r}"
            )
    elif kind == "bool":
        if not isinstance(value, bool):
            raise ScenarioError(src, key, f"must be {_type_name(kind)}, got {value!r}")
    elif kind == "floats":
        if not isinstance(value, list) or any(
            isinstance(x, bool) or not isinstance(x, int | float) for x in value
        ):
            raise ScenarioError(src, key, f"must be {_type_name(kind)}, got {value!r}")
        value = [float(x) for x in value]
        if not all(math.isfinite(x) for x in value):
            raise ScenarioError(src, key, "must contain only finite numbers")
    if spec.check is not None and value is not None:
        msg = spec.check(value)
        if msg:
            raise ScenarioError(src, key, msg)
    return value


def _validate_table(src: str, prefix: str, schema: Mapping[str, Any], data: Any) -> dict[str, Any]:
    if not isinstance(data, dict):
        raise ScenarioError(src, prefix, f"must be a table, got {data!r}")
    for k in data:
        if k not in schema:
            valid = ", ".join(sorted(schema))
            raise ScenarioError(src, _join(prefix, k), f"unknown key (valid here: {valid})")
    out: dict[str, Any] = {}
    for k, spec in schema.items():
        key = _join(prefix, k)
        if isinstance(spec, dict):
            out[k] = _validate_table(src, key, spec, data.get(k, {}))
        elif isinstance(spec, TableList):
            items = data.get(k, [])
            if not isinstance(items, list):
                raise ScenarioError(src, key, "must be a list of tables")
            if len(items) < spec.min_len:
                raise ScenarioError(src, key, f"needs at least {spec.min_len} entries")
            out[k] = [
                _validate_table(src, f"{key}[{i}]", spec.schema, item)
                for i, item in enumerate(items)
            ]
        elif k in data:
            out[k] = _coerce(src, key, spec, data[k])
        elif spec.default is REQUIRED:
            raise ScenarioError(src, key, "is required")
        else:
            out[k] = copy.deepcopy(spec.default)
    return out


def _join(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if prefix else key


def _check_cross_fields(src: str, sc: Scenario) -> None:
    plan = sc["plan"]
    t = plan["start_s"]
    for mv in plan["movements"]:
        t += mv["duration_s"] + mv["hold_s"]
    last = plan["movements"][-1]
    end = t - last["hold_s"]
    if end > sc["duration_s"]:
        raise ScenarioError(
            src,
            "duration_s",
            f"must cover the plan, which ends at {end:g} s (got {sc['duration_s']:g})",
        )
    pert = plan["perturbation"]
    if pert["kind"] != "none":
        if plan["leader"] != "robot":
            raise ScenarioError(src, "plan.perturbation.kind", "needs plan.leader = 'robot'")
        band = pert["band_hz"]
        if len(band) != 2 or not band[0] < band[1]:
            raise ScenarioError(src, "plan.perturbation.band_hz", "must be [low, high], low < high")
    imp = sc["robot"]["impedance"]
    for law in ("proposed", "arbitrary"):
        p = imp[law]
        if p["shape"] == "table":
            key = f"robot.impedance.{law}"
            n = len(p["time_s"])
            if n < 2:
                raise ScenarioError(src, f"{key}.time_s", "shape = 'table' needs >= 2 points")
            if len(p["damping_nspm"]) != n or len(p["stiffness_npm"]) != n:
                raise ScenarioError(
                    src, key, "time_s, damping_nspm and stiffness_npm must have the same length"
                )
            if any(b <= a for a, b in zip(p["time_s"], p["time_s"][1:], strict=False)):
                raise ScenarioError(src, f"{key}.time_s", "must be strictly increasing")
            if law == imp["law"] and min(p["damping_nspm"]) <= 0 and imp["virtual_mass_kg"] == 0:
                raise ScenarioError(
                    src, f"{key}.damping_nspm", "must stay > 0 when virtual_mass_kg = 0"
                )
    if imp["virtual_mass_kg"] == 0:
        law = imp["law"]
        damping_floor = (
            imp["constant"]["damping_nspm"]
            if law == "constant"
            else min(imp[law]["c0_nspm"], imp[law]["c_inf_nspm"])
        )
        if damping_floor <= 0:
            raise ScenarioError(
                src, f"robot.impedance.{law}", "damping must stay > 0 when virtual_mass_kg = 0"
            )


def validate(data: Mapping[str, Any], *, source: str = "<scenario>") -> Scenario:
    """Validate raw TOML data against :data:`SCHEMA` and fill in defaults.

    Raises:
        ScenarioError: The first rule broken, naming ``source``, the key path and the rule.
    """
    sc = _validate_table(source, "", SCHEMA, dict(data))
    _check_cross_fields(source, sc)
    return sc


def read_toml(path: Path) -> dict[str, Any]:
    """Read a TOML file, turning syntax and I/O errors into :class:`ScenarioError`."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ScenarioError(str(path), "", "file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(str(path), "", f"invalid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(str(path), "", f"cannot read: {exc}") from None


_BARE_WORD = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")


def parse_override(text: str, *, source: str = "--set") -> tuple[list[str], Any]:
    """Parse ``KEY.PATH=VALUE``; VALUE is TOML (a bare word is taken as a string)."""
    if "=" not in text:
        raise ScenarioError(source, text, "expected KEY=VALUE with a dotted key path")
    key, raw = text.split("=", 1)
    key, raw = key.strip(), raw.strip()
    parts = key.split(".")
    if not key or not all(re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", p) for p in parts):
        raise ScenarioError(
            source, key, "invalid key path (dotted names, e.g. robot.impedance.law)"
        )
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        if _BARE_WORD.match(raw) and raw not in ("true", "false", "inf", "nan"):
            value = raw
        else:
            raise ScenarioError(source, key, f"value is not valid TOML: {raw!r}") from None
    return parts, value


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Return a copy of raw scenario ``data`` with each ``KEY=VALUE`` override applied."""
    out = copy.deepcopy(data)
    for text in overrides:
        parts, value = parse_override(text)
        node: Any = out
        schema: Any = SCHEMA
        for i, p in enumerate(parts):
            where = ".".join(parts[: i + 1])
            if not isinstance(schema, dict) or p not in schema:
                raise ScenarioError("--set", where, "unknown key")
            schema = schema[p]
            if i == len(parts) - 1:
                if isinstance(schema, dict):
                    raise ScenarioError("--set", where, "is a table; set one of its keys")
                node[p] = value
            else:
                if isinstance(schema, TableList):
                    raise ScenarioError("--set", where, "lists of tables cannot be set with --set")
                node = node.setdefault(p, {})
                if not isinstance(node, dict):
                    raise ScenarioError("--set", where, "is not a table in the scenario file")
    return out


@dataclass
class LoadedScenario:
    """A validated scenario and where it came from.

    Attributes:
        scenario: The resolved scenario (all defaults filled in).
        path: Source file.
        overrides: The ``--set`` overrides applied, in order.
    """

    scenario: Scenario
    path: Path
    overrides: list[str] = field(default_factory=list)

    @property
    def sha256(self) -> str:
        """Hash of the resolved scenario (stable key order), identifying the experiment."""
        return scenario_hash(self.scenario)


def load(
    path: str | Path, *, overrides: list[str] | None = None, seed: int | None = None
) -> LoadedScenario:
    """Read, override and validate a scenario file.

    Args:
        path: TOML file.
        overrides: ``KEY.PATH=VALUE`` strings (``--set``), applied before validation.
        seed: Replaces ``seed`` when given (``--seed``).

    Raises:
        ScenarioError: Bad file, bad override or a broken rule.
    """
    p = Path(path)
    data = read_toml(p)
    overrides = list(overrides or [])
    if overrides:
        data = apply_overrides(data, overrides)
    if seed is not None:
        if seed < 0:
            raise ScenarioError("--seed", "seed", f"must be >= 0, got {seed}")
        data["seed"] = seed
    source = str(p) if not overrides else f"{p} (with --set)"
    return LoadedScenario(validate(data, source=source), p, overrides)


def _strip_none(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _strip_none(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list):
        return [_strip_none(v) for v in obj]
    return obj


def to_toml(sc: Scenario) -> str:
    """Serialise a resolved scenario to TOML (unset optional keys are left out)."""
    import tomli_w

    return tomli_w.dumps(_strip_none(sc))


def scenario_hash(sc: Scenario) -> str:
    """SHA-256 of the canonical TOML of a resolved scenario."""
    return hashlib.sha256(to_toml(sc).encode()).hexdigest()


def build_plan(sc: Scenario) -> MovementPlan:
    """The leader's intended minimum-jerk plan of a resolved scenario."""
    p = sc["plan"]
    mvs = p["movements"]
    return MovementPlan.from_segments(
        start_s=p["start_s"],
        start_m=p["start_m"],
        targets_m=[m["to_m"] for m in mvs],
        durations_s=[m["duration_s"] for m in mvs],
        holds_s=[m["hold_s"] for m in mvs],
    )
