"""The documentation is true to the code.

* docs/cli.md and docs/api.md are what docs/build_reference.py generates from the code as
  it is now (regenerated in memory and compared);
* every ``quasistatic ...`` command line quoted in a shell code block of the guides
  (QUOTING_PAGES) parses with the parser of the commands registered now.
"""

from __future__ import annotations

import difflib
import importlib.util
import re
import shlex
from pathlib import Path

import pytest

from quasistatic.cli import build_parser

DOCS = Path(__file__).resolve().parent.parent / "docs"
#: guides whose shell blocks quote runnable command lines (usage synopses are ```text blocks)
QUOTING_PAGES = ("../README.md", "quickstart.md", "howto.md", "loaders.md", "md.md", "report.md", "triaxial.md")
REGENERATE = "regenerate with `.venv/bin/python docs/build_reference.py`"


def _builder():
    spec = importlib.util.spec_from_file_location("_docs_build_reference", DOCS / "build_reference.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _compare(page: str, text: str) -> None:
    path = DOCS / page
    assert path.exists(), f"docs/{page} is missing; {REGENERATE}"
    old = path.read_text(encoding="utf-8")
    if old != text:
        diff = "".join(list(difflib.unified_diff(old.splitlines(True), text.splitlines(True), f"docs/{page}",
                                                 "generated", n=1))[:40])
        pytest.fail(f"docs/{page} is out of date with the code; {REGENERATE}\n{diff}")


def test_cli_reference_is_up_to_date():
    _compare("cli.md", _builder().render_cli())


def test_api_reference_is_up_to_date():
    _compare("api.md", _builder().render_api())


def test_cli_reference_lists_every_registered_command():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    text = (DOCS / "cli.md").read_text(encoding="utf-8")
    for name in sub.choices:
        assert f"## `quasistatic {name}`" in text, f"command {name} missing from docs/cli.md; {REGENERATE}"


# -- command lines quoted in the guides ----------------------------------------------------------------
_FENCE = re.compile(r"^```\s*([\w+-]*)")
#: Code blocks whose lines are commands (outputs go in ```text blocks and are not parsed).
SHELL_BLOCKS = {"", "sh", "bash", "shell", "console", "zsh"}
_STOP = {"|", ">", ">>", "2>", "2>&1", "&&", ";", "||", "&"}


def quoted_commands(page: str) -> list[tuple[str, int, list[str]]]:
    """(page, line number, argv) of every ``quasistatic`` command in the page's shell code blocks."""
    out = []
    inside, shell = False, False
    pending, start = "", 0
    for k, line in enumerate((DOCS / page).read_text(encoding="utf-8").splitlines(), 1):
        fence = _FENCE.match(line.strip())
        if fence:
            inside = not inside
            shell = inside and fence.group(1).lower() in SHELL_BLOCKS
            pending = ""
            continue
        if not shell:
            continue
        text = line.strip()
        if pending:
            text = pending + " " + text
        else:
            start = k
        if text.endswith("\\"):
            pending = text[:-1]
            continue
        pending = ""
        if text.startswith("$ "):
            text = text[2:]
        try:
            words = shlex.split(text, comments=True)
        except ValueError:
            continue
        if not words or Path(words[0]).name != "quasistatic":
            continue
        argv = []
        for w in words[1:]:
            if w in _STOP or w.startswith((">", "2>")):
                break
            argv.append(w)
        out.append((page, start, argv))
    return out


COMMANDS = [c for page in QUOTING_PAGES if (DOCS / page).exists() for c in quoted_commands(page)]


@pytest.mark.parametrize("page", QUOTING_PAGES)
def test_guides_quote_commands(page):
    assert (DOCS / page).exists(), f"docs/{page} is missing"
    assert quoted_commands(page), f"docs/{page} quotes no `quasistatic` command line"


@pytest.mark.parametrize("page,line,argv", COMMANDS, ids=[f"{p}:{n}" for p, n, _ in COMMANDS])
def test_quoted_command_parses(page, line, argv, capsys):
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        err = capsys.readouterr().err.strip().splitlines()
        if exc.code == 0:  # --help / --version
            return
        pytest.fail(f"docs/{page}, line {line}: `quasistatic {shlex.join(argv)}` does not parse: "
                    f"{err[-1] if err else exc}")
    assert getattr(args, "func", None) is not None, (
        f"docs/{page}, line {line}: `quasistatic {shlex.join(argv)}` names no command")
