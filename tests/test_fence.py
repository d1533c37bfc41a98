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


# The one allowed core → app import: ILCResult.plot_* reach the figures of app/plots.py (one
# implementation for the CLI and Python users; matplotlib is app-side), inside the methods only,
# so importing the core imports neither the app nor matplotlib (test_plot_import_is_lazy).
_FIGURES = ("tracking_figure", "mae_figure", "control_figure")
ALLOWED = {"results.py": {"pdtilc_pin.app.plots", *(f"pdtilc_pin.app.plots.{f}" for f in _FIGURES)}}


def test_core_never_imports_the_app():
    core_files = [p for p in PACKAGE.rglob("*.py") if "app" not in p.relative_to(PACKAGE).parts]
    assert len(core_files) > 10
    offenders = {
        str(p.relative_to(PACKAGE)): sorted(
            n
            for n in _imports(p)
            if n.startswith("pdtilc_pin.app") and n not in ALLOWED.get(str(p.relative_to(PACKAGE)), ())
        )
        for p in core_files
    }
    offenders = {k: v for k, v in offenders.items() if v}
    assert offenders == {}, f"core modules import the app layer: {offenders}"


def test_the_app_does_import_the_core():
    # The check above would pass vacuously if the resolver saw no import at all.
    assert "pdtilc_pin.results" in _imports(PACKAGE / "app" / "report.py")


def test_plot_import_is_lazy():
    import subprocess
    import sys

    code = (
        "import sys, pdtilc_pin, pdtilc_pin.results; "
        "print(sorted(m for m in sys.modules if m.startswith(('matplotlib', 'pdtilc_pin.app'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]", out


def test_the_allowed_import_is_only_inside_functions():
    import ast

    tree = ast.parse((PACKAGE / "results.py").read_text(encoding="utf-8"))
    top = [n for n in tree.body if isinstance(n, ast.ImportFrom) and n.module and "app" in n.module]
    assert top == []
