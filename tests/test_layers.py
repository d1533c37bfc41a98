"""The core's layers: no import cycle, no import that points upward (beside tests/test_fence.py).

CI also runs import-linter on the same contract (``lint-imports``, config in pyproject.toml);
this test reads that config and checks it with the AST, so it runs without import-linter too.
"""

from __future__ import annotations

import sys
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from import_structure import figures, imports_of, module_names  # noqa: E402

MODULES = module_names(ROOT / "src" / "pdtilc_pin", None)
CONTRACTS = {
    c["id"]: c for c in tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]
}


def _layer_of(module: str, layers: list[list[str]]) -> tuple[int, str] | None:
    """(layer index, the sibling it belongs to), by the longest matching prefix."""
    best = None
    for i, siblings in enumerate(layers):
        for name in siblings:
            if (module == name or module.startswith(name + ".")) and (best is None or len(name) > len(best[1])):
                best = (i, name)
    return best


def _violations(contract: dict) -> list[str]:
    prefix = [f"{c}." for c in contract.get("containers", [])] or [""]
    layers = [[prefix[0] + s.strip() for s in layer.split("|")] for layer in contract["layers"]]
    bad = []
    # import-linter's exceptions ("a -> b"), each explained in pyproject.toml
    ignored = [tuple(x.strip() for x in rule.split("->")) for rule in contract.get("ignored_imports", [])]
    for module, path in MODULES.items():
        mine = _layer_of(module, layers)
        if mine is None:
            continue
        for target in imports_of(module, path, MODULES):
            theirs = _layer_of(target, layers)
            if theirs is None or theirs[1] == mine[1]:
                continue
            allowed = any(module == a and (target == b or target.startswith(b + ".")) for a, b in ignored)
            if theirs[0] <= mine[0] and not allowed:
                bad.append(f"{module} -> {target}")
    return sorted(bad)


def test_core_layers_hold():
    assert _violations(CONTRACTS["core-layers"]) == []


def test_sim_layers_hold():
    assert _violations(CONTRACTS["sim-layers"]) == []


def test_the_check_sees_an_upward_import():
    # The checks above would pass vacuously if no import were resolved: invert the order and they fail.
    contract = dict(CONTRACTS["core-layers"], layers=list(reversed(CONTRACTS["core-layers"]["layers"])))
    assert "pdtilc_pin.learning -> pdtilc_pin.sim" in _violations(contract)


def test_core_has_no_import_cycle():
    core = {m for m in MODULES if not m.startswith("pdtilc_pin.app")}
    found = figures(MODULES, core)
    assert found["cycle_members"] == []
    assert found["upward"] == 0
