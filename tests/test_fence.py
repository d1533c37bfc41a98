"""The core never imports the application layer (config, CLI, paper, report, plots, viewer)."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "pdtilc_pin"


def _imports(path: Path) -> set[str]:
    """Absolute names of the pdtilc_pin modules a file imports (relative imports resolved)."""
    module = ".".join(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if module.endswith(".__init__"):
        module = module[: -len(".__init__")]
        package = module
    else:
        package = module.rsplit(".", 1)[0]
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            names.add(target)
            names.update(f"{target}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    return {n for n in names if n.startswith("pdtilc_pin")}


def test_core_never_imports_the_app():
    core_files = [p for p in PACKAGE.rglob("*.py") if "app" not in p.relative_to(PACKAGE).parts]
    assert len(core_files) > 10
    offenders = {
        str(p.relative_to(PACKAGE)): sorted(n for n in _imports(p) if n.startswith("pdtilc_pin.app"))
        for p in core_files
    }
    offenders = {k: v for k, v in offenders.items() if v}
    assert offenders == {}, f"core modules import the app layer: {offenders}"


def test_the_app_does_import_the_core():
    # The check above would pass vacuously if the resolver saw no import at all.
    assert "pdtilc_pin.results" in _imports(PACKAGE / "app" / "report.py")
