"""Every fenced block of README.md and docs/*.md runs as written, or says why not (docs/conventions.md).

How a block is handled, by its language and the ``<!-- doc-test … -->`` comments on the lines just
above its fence:

- ``python``: executed in a fresh namespace, in a temporary folder (one per page, shared by its
  blocks in order).
- ``bash``: every line (its ``# comment`` dropped), split at ``&&``; a ``pdtilc …`` command runs
  through the CLI's ``main`` in that folder (with ``examples/`` copied in) and must exit 0.
  ``<!-- doc-test args: OPTIONS -->`` appends OPTIONS to every command of the block that runs trials
  (``TRIAL_COMMANDS``): the
  one documented way to shorten a command here (later options win in argparse, so
  ``--trials 2`` replaces the block's ``--trials 8``). A command that does not run here is named
  by ``<!-- doc-test not-run: COMMAND | REASON -->``; any other command fails the test.
- ``toml``: a first line ``# file: NAME`` writes it to NAME in the folder (a later block uses it);
  a sweep file (``base`` / ``[axes]``) is expanded and every point validated (``parse_sweep``);
  a config with ``[robot]`` is validated (``parse_config``); a fragment without it is validated
  on ``<!-- doc-test robot: NAME [in DIR] -->`` (its relative paths resolved from DIR).
- ``<!-- doc-test expect: REGEX -->``: the block's output (stdout of its commands) must match.
- ``<!-- doc-test skip: REASON -->``: not run, with its reason; ``<!-- doc-test elsewhere:
  tests/FILE.py::TEST -->``: run by that test (which must exist); ``text``: prose in a box (a
  layout, a diagram, pseudo-code), not a program.

``test_every_block_is_accounted_for`` lists every block that is not run here, with its reason.
"""

from __future__ import annotations

import io
import re
import shlex
import shutil
from contextlib import redirect_stdout
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from pdtilc_pin.app.config import tomllib

ROOT = Path(__file__).resolve().parents[1]
PAGES = ["README.md", *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs").glob("*.md"))]
LANGUAGES = ("python", "bash", "toml", "text")
TRIAL_COMMANDS = ("paper", "run", "compare", "robustness", "dryrun")
"""The commands that run trials: ``doc-test args`` is appended to these only."""
MARKER = re.compile(r"^<!-- doc-test ([a-z-]+): (.*) -->$")


@dataclass
class Block:
    page: str
    line: int  # of the opening fence, 1-based
    lang: str
    code: str
    marks: list[tuple[str, str]] = field(default_factory=list)

    def mark(self, kind: str) -> list[str]:
        return [value for k, value in self.marks if k == kind]

    def __str__(self) -> str:
        return f"{self.page}:{self.line} ({self.lang})"


def blocks(page: str) -> list[Block]:
    """The fenced blocks of a page, with the doc-test comments right above each."""
    lines = (ROOT / page).read_text(encoding="utf-8").splitlines()
    found, i = [], 0
    while i < len(lines):
        if lines[i].startswith("```"):
            lang, start = lines[i][3:].strip(), i
            end = next(j for j in range(i + 1, len(lines)) if lines[j].startswith("```"))
            marks, k = [], i - 1
            while k >= 0 and MARKER.match(lines[k]):
                m = MARKER.match(lines[k])
                assert m
                marks.insert(0, (m.group(1), m.group(2)))
                k -= 1
            found.append(Block(page, start + 1, lang, "\n".join(lines[i + 1 : end]) + "\n", marks))
            i = end + 1
        else:
            i += 1
    return found


ALL = [b for page in PAGES for b in blocks(page)]


def test_every_block_has_a_language_and_known_marks():
    kinds = {"skip", "elsewhere", "args", "not-run", "robot", "expect"}
    for b in ALL:
        assert b.lang in LANGUAGES, f"{b}: give the fence a language ({', '.join(LANGUAGES)})"
        assert {k for k, _ in b.marks} <= kinds, f"{b}: unknown doc-test mark in {b.marks}"


def test_every_block_is_accounted_for(capsys):
    """What is not run here, and why (printed with -s; every reason non-empty)."""
    unrun = []
    for b in ALL:
        for reason in b.mark("skip"):
            unrun.append(f"{b}: skipped: {reason}")
        for where in b.mark("elsewhere"):
            file, _, test = where.partition("::")
            assert f"def {test}(" in (ROOT / file).read_text(encoding="utf-8"), f"{b}: {where} does not exist"
            unrun.append(f"{b}: run by {where}")
        for entry in b.mark("not-run"):
            command, _, reason = entry.partition(" | ")
            assert command and reason.strip(), f"{b}: not-run needs 'COMMAND | REASON', got {entry!r}"
            unrun.append(f"{b}: not run: `{command}`: {reason}")
        if b.lang == "text":
            unrun.append(f"{b}: text (a layout, a diagram or pseudo-code)")
    with capsys.disabled():
        print(f"\n{len(ALL)} blocks; not run here ({len(unrun)}):\n  " + "\n  ".join(unrun))
    assert all(line.split(": ", 2)[-1].strip() for line in unrun)


def _commands(code: str) -> list[str]:
    """The commands of a bash block: one per line, comments dropped, ``a && b`` split."""
    out = []
    for line in code.splitlines():
        line = re.sub(r"\s+#.*$", "", line).strip()
        if line and not line.startswith("#"):
            out += [part.strip() for part in line.split("&&")]
    return out


def _run_bash(b: Block) -> str:
    from pdtilc_pin.app.cli import main

    skipped = {entry.partition(" | ")[0].strip() for entry in b.mark("not-run")}
    extra = shlex.split(" ".join(b.mark("args")))
    out = io.StringIO()
    for command in _commands(b.code):
        if command in skipped:
            continue
        argv = shlex.split(command)
        assert argv[0] == "pdtilc", f"{b}: `{command}` is not a pdtilc command: mark it not-run with a reason"
        argv += extra if argv[1] in TRIAL_COMMANDS else []
        with redirect_stdout(out):
            code = main(argv[1:])
        assert code == 0, f"{b}: `{' '.join(argv)}` exited {code}"
    return out.getvalue()


def _check_toml(b: Block, folder: Path) -> str:
    from pdtilc_pin.app.config import parse_config
    from pdtilc_pin.app.sweep import parse_sweep

    doc = tomllib.loads(b.code)
    first = b.code.splitlines()[0]
    name = first.removeprefix("# file:").strip() if first.startswith("# file:") else None
    if name:
        (folder / name).write_text(b.code, encoding="utf-8")
    source = str(folder / (name or "block.toml"))
    if "base" in doc or "axes" in doc:
        spec = parse_sweep(doc, source_file=source)
        return f"sweep: {spec.points} points × {spec.seeds} seeds"
    if "robot" not in doc:
        (robot,) = b.mark("robot") or [None]
        assert robot, f"{b}: a fragment without [robot]: give <!-- doc-test robot: NAME [in DIR] -->"
        robot, _, where = robot.partition(" in ")
        doc = {**doc, "robot": {"source": robot}}
        source = str(ROOT / where / "block.toml") if where else source
    parse_config(doc, source_file=source)
    return "config: valid"


@pytest.mark.parametrize("page", PAGES)
def test_page_blocks_run_as_written(page, tmp_path, monkeypatch):
    from pdtilc_pin.laws import LAWS

    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    monkeypatch.chdir(tmp_path)
    registered = dict(LAWS)
    try:
        for b in blocks(page):
            if b.mark("skip") or b.mark("elsewhere") or b.lang == "text":
                continue
            if b.lang == "python":
                out = io.StringIO()
                with redirect_stdout(out):
                    exec(compile(b.code, f"{page}:{b.line}", "exec"), {"__name__": "__main__"})
                printed = out.getvalue()
            elif b.lang == "bash":
                printed = _run_bash(b)
            else:
                printed = _check_toml(b, tmp_path)
            for pattern in b.mark("expect"):
                assert re.search(pattern, printed, flags=re.M), f"{b}: expected /{pattern}/ in:\n{printed[-3000:]}"
    finally:  # a block that registers a law (docs/adding-a-law.md) leaves the registry as it was
        LAWS.clear()
        LAWS.update(registered)


def test_readme_lists_every_option_of_pdtilc_paper():
    import argparse

    from pdtilc_pin.app.cli import build_parser

    (sub,) = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    flags = {s for a in sub.choices["paper"]._actions for s in a.option_strings if s.startswith("--")} - {"--help"}
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    match = re.search(r"Options \(`pdtilc paper --help`.*?\):\s*`([^`]*)`", readme, flags=re.S)
    assert match, "the README's option list of pdtilc paper"
    assert set(re.findall(r"--[a-z][a-z-]*", match.group(1))) == flags
