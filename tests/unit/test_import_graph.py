"""The package's layering, read from the source with ``ast`` (nothing is imported).

Three rules keep the scenario schema behind one assembly step and the cores free of MuJoCo and
Rerun (``docs/design.md``, README "Layout"):

(a) **Who imports the scenario model.**  Only ``assembly.py`` (the one module that reads a
    resolved scenario), ``scenario.py`` itself and ``scenario_docs.py`` (which documents the
    schema) import the model classes of :mod:`coopcarry.scenario`: any name ending in ``Spec``,
    ``Scenario`` or ``ArmOverrides``.  Every other module may import only the loading and
    serialising names (:data:`LOADING_NAMES`), and neither the module object itself
    (``from . import scenario``, ``import coopcarry.scenario``) nor ``*``.
(b) **Who reads scenario fields.**  No module but those three contains an attribute access whose
    attribute is a top-level field group of the scenario (``plan``, ``robot``, ``human``,
    ``sensor``, ``scene``, ``log``) on an expression whose last name is ``scenario``, ``sc`` or
    ``loaded``: ``loaded.scenario.robot``, ``sc.plan``, ``self.scenario.sensor``.  This is a
    naming heuristic, not type inference: it catches the way the code base names a scenario,
    and it is what rule (a) leaves open (a module can be handed a ``Scenario`` object without
    importing its class).
(c) **Pure cores.**  The cores (:data:`PURE_CORES` and everything in ``identification/``)
    import neither ``mujoco`` nor ``rerun``, at module level or inside functions.

Known exceptions to a rule are listed in :data:`KNOWN_EXCEPTIONS` with their reason; the test
fails when a new one appears and also when a listed one disappears (then delete the entry).
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

from ..conftest import ROOT

PACKAGE = ROOT / "src" / "coopcarry"

#: Modules allowed to use the scenario model (rules a and b).
SCENARIO_OWNERS = frozenset({"assembly", "scenario", "scenario_docs"})
#: What other modules may import from coopcarry.scenario.
LOADING_NAMES = frozenset(
    {
        "load",
        "from_data",
        "LoadedScenario",
        "read_toml",
        "to_toml",
        "validate",
        "scenario_hash",
        "apply_overrides",
        "parse_override",
        "as_loaded",
    }
)
MODEL_SUFFIXES = ("Spec", "Scenario", "ArmOverrides")
FIELD_GROUPS = frozenset({"plan", "robot", "human", "sensor", "scene", "log"})
SCENARIO_NAMES = frozenset({"scenario", "sc", "loaded"})
PURE_CORES = frozenset(
    {
        "trajectory",
        "impedance",
        "admittance",
        "controller",
        "human",
        "roles",
        "sensor",
        "filters",
        "metrics",
        "scenario",
        "subjects",
        "perturbation",
        "coupled_loop",
    }
)
FORBIDDEN_IN_CORES = ("mujoco", "rerun")

#: (rule, module, what) -> reason.  Each entry is a real violation in src, kept visible here
#: until the code is changed; remove the entry with the fix.
KNOWN_EXCEPTIONS: dict[tuple[str, str, str], str] = {}


@dataclass(frozen=True)
class Module:
    name: str  # dotted, relative to coopcarry: "assembly", "identification.batch"
    path: Path
    tree: ast.Module

    @property
    def package(self) -> list[str]:
        """The package the module lives in, as parts of the absolute name."""
        parts = ["coopcarry", *self.name.split(".")]
        return parts if self.path.name == "__init__.py" else parts[:-1]


def _modules() -> list[Module]:
    out = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1] or ["__init__"]
        out.append(Module(".".join(parts), path, ast.parse(path.read_text(), str(path))))
    return out


MODULES = _modules()


def _absolute(mod: Module, node: ast.ImportFrom) -> str:
    """The absolute module name of a ``from X import ...`` (relative imports resolved)."""
    if not node.level:
        return node.module or ""
    base = mod.package[: len(mod.package) - (node.level - 1)]
    return ".".join([*base, *([node.module] if node.module else [])])


def _imported_modules(mod: Module) -> list[tuple[int, str]]:
    """``(line, absolute module name)`` of every import in the module, functions included.

    ``from P import a`` yields both ``P`` and ``P.a`` (``a`` may be a submodule).
    """
    out = []
    for node in ast.walk(mod.tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = _absolute(mod, node)
            out.append((node.lineno, base))
            out += [(node.lineno, f"{base}.{a.name}") for a in node.names]
    return out


def _from_scenario(mod: Module) -> list[tuple[int, str]]:
    """``(line, name)`` the module takes from coopcarry.scenario (``<module>`` for the module)."""
    out = []
    for node in ast.walk(mod.tree):
        if isinstance(node, ast.ImportFrom):
            base = _absolute(mod, node)
            if base == "coopcarry.scenario":
                out += [(node.lineno, a.name) for a in node.names]
            elif base == "coopcarry":
                out += [(node.lineno, "<module>") for a in node.names if a.name == "scenario"]
        elif isinstance(node, ast.Import):
            out += [(node.lineno, "<module>") for a in node.names if a.name == "coopcarry.scenario"]
    return out


def _is_model_name(name: str) -> bool:
    return name != "LoadedScenario" and name.endswith(MODEL_SUFFIXES)


def _last_name(node: ast.expr) -> str | None:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        return node.attr
    return None


def _field_reads(mod: Module) -> list[tuple[int, str]]:
    out = []
    for node in ast.walk(mod.tree):
        if (
            isinstance(node, ast.Attribute)
            and node.attr in FIELD_GROUPS
            and _last_name(node.value) in SCENARIO_NAMES
        ):
            out.append((node.lineno, ast.unparse(node)))
    return out


def _is_core(mod: Module) -> bool:
    return mod.name in PURE_CORES or mod.name.split(".")[0] == "identification"


def _violations(rule: str) -> dict[tuple[str, str, str], str]:
    """(rule, module, what) -> where, for every module the rule applies to."""
    found: dict[tuple[str, str, str], str] = {}
    for mod in MODULES:
        where = mod.path.relative_to(ROOT).as_posix()
        if rule == "a" and mod.name not in SCENARIO_OWNERS:
            for line, name in _from_scenario(mod):
                if name not in LOADING_NAMES:
                    kind = "model class" if _is_model_name(name) else "not a loading name"
                    found[("a", mod.name, name)] = f"{where}:{line} ({kind})"
        elif rule == "b" and mod.name not in SCENARIO_OWNERS:
            for line, text in _field_reads(mod):
                found[("b", mod.name, text)] = f"{where}:{line}"
        elif rule == "c" and _is_core(mod):
            for line, name in _imported_modules(mod):
                if name.split(".")[0] in FORBIDDEN_IN_CORES:
                    found[("c", mod.name, name.split(".")[0])] = f"{where}:{line}"
    return found


def _scenario_imports() -> dict[str, list[str]]:
    """Module -> what it imports from coopcarry.scenario, for every module that does."""
    table = {m.name: sorted({n for _, n in _from_scenario(m)}) for m in MODULES}
    return {name: names for name, names in table.items() if names}


def _check(rule: str, explain: str) -> None:
    found = _violations(rule)
    known = {k for k in KNOWN_EXCEPTIONS if k[0] == rule}
    new = sorted(set(found) - known)
    gone = sorted(known - set(found))
    lines = [f"  {k[1]}: {k[2]}: {found[k]}" for k in new]
    if new and rule == "a":
        lines.append("what each module imports from coopcarry.scenario:")
        lines += [f"  {name}: {', '.join(names)}" for name, names in _scenario_imports().items()]
    assert not new, f"rule ({rule}) broken: {explain}\n" + "\n".join(lines)
    assert not gone, f"rule ({rule}): fixed, remove from KNOWN_EXCEPTIONS: {gone}"


def test_the_tree_is_parsed():
    names = {m.name for m in MODULES}
    assert {"assembly", "scenario", "simulation", "identification.batch"} <= names
    assert {m.name for m in MODULES if _is_core(m)} >= PURE_CORES
    assert {"assembly", "runner", "cli"} <= set(_scenario_imports())


def test_only_the_assembly_step_imports_the_scenario_model():
    _check(
        "a",
        "only assembly.py, scenario.py and scenario_docs.py may import the scenario model "
        f"(names ending in {', '.join(MODEL_SUFFIXES)}, or the module itself); others may "
        f"import only {', '.join(sorted(LOADING_NAMES))}. Take typed parts from "
        "coopcarry.assembly instead:",
    )


def test_only_the_assembly_step_reads_scenario_fields():
    _check(
        "b",
        "a scenario field group "
        f"({', '.join(sorted(FIELD_GROUPS))}) is read outside assembly.py/scenario.py/"
        "scenario_docs.py; put the read into coopcarry.assembly and pass the typed part:",
    )


def test_pure_cores_import_neither_mujoco_nor_rerun():
    _check(
        "c",
        "a pure core imports mujoco or rerun (module level or inside a function); move the "
        "MuJoCo/Rerun part into the shell (scene, simulation, recording, rrd, runner):",
    )


@pytest.mark.parametrize(
    ("source", "rule", "expected"),
    [
        ("from .scenario import Scenario, load", "a", {"Scenario"}),
        ("from coopcarry.scenario import RobotSpec", "a", {"RobotSpec"}),
        ("from . import scenario", "a", {"<module>"}),
        ("import coopcarry.scenario as s", "a", {"<module>"}),
        ("from .scenario import LoadedScenario, to_toml", "a", set()),
        ("def f(loaded):\n    return loaded.scenario.robot.impedance", "b", {"robot"}),
        ("def f(self):\n    return self.sc.plan", "b", {"plan"}),
        ("def f(parts):\n    return parts.scene.model", "b", set()),
        ("def f():\n    import mujoco\n", "c", {"mujoco"}),
        ("from rerun.chunk import RrdReader", "c", {"rerun"}),
        ("import numpy", "c", set()),
    ],
)
def test_the_rules_catch_what_they_describe(source, rule, expected):
    mod = Module("trajectory", PACKAGE / "trajectory.py", ast.parse(source))
    if rule == "a":
        got = {n for _, n in _from_scenario(mod) if n not in LOADING_NAMES}
    elif rule == "b":
        got = {text.rsplit(".", 1)[1] for _, text in _field_reads(mod)}
    else:
        got = {n.split(".")[0] for _, n in _imported_modules(mod)} & set(FORBIDDEN_IN_CORES)
    assert got == expected
