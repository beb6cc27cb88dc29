"""Regenerate the outputs quoted in README.md, docs/quickstart.md and docs/howto.md from the build.

    python docs/regenerate_outputs.py                  # rewrite the generated blocks (and the demo figure)
    python docs/regenerate_outputs.py --check          # compare only; exit 1 at the first differing lines
    python docs/regenerate_outputs.py --pages quickstart --check

A generated output is a ```text block preceded by a marker (blocks without one are hand-written
and left alone):

    <!-- output: NAME -->                the output of the code block just above
    <!-- output: NAME $ COMMAND -->      the output of ``quasistatic COMMAND`` (the last run of that
                                         line in a shell block above; run here if none)
    <!-- output: NAME $ COMMAND ; from START [to STOP] -->
                                         only the lines from the first one matching the regular
                                         expression START to the next blank line, or to the next
                                         one matching STOP (excluded): e.g. the table of
                                         ``quasistatic demo``
    <!-- figure: GLOB -->                before a line ``![...](PATH)``: the file GLOB made by the
                                         commands above is copied to PATH (checked to exist with
                                         --check; images are not compared, their bytes depend on
                                         the matplotlib version)

The guides are run top to bottom, as a reader would, in one temporary folder that links the
repository's ``tests/`` (the how-tos read ``tests/data``): every ``quasistatic`` line of a shell
block and every Python block, each in its own process with the current tree on PYTHONPATH,
stdout and stderr together. The quickstart runs before the how-tos (they read its ``fcc.h5``).
The README runs only what its markers name (``quasistatic demo``, about a minute).

Timings are not compared: before comparing, every number followed by `` s`` and the last column
of a table whose header ends in ``(s)`` (the demo's MD CPU) become ``<s>``; a block whose
outputs differ only there is left as it is.
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: page name -> (file, whether its code blocks are run); in running order
PAGES = {"quickstart": ("docs/quickstart.md", True), "howto": ("docs/howto.md", True),
         "readme": ("README.md", False)}
#: pages whose files a page reads (run first, not compared)
NEEDS = {"howto": ("quickstart",)}
SHELL = {"sh", "bash", "shell", "console"}
_FENCE = re.compile(r"^```\s*([\w+-]*)\s*$")
_OUTPUT = re.compile(r"^<!--\s*output:\s*(?P<name>[\w.-]+)\s*(?:\$\s*(?P<cmd>.*?))?"
                     r"\s*(?:;\s*from\s+(?P<start>.*?)(?:\s+to\s+(?P<stop>.*?))?)?\s*-->\s*$")
_FIGURE = re.compile(r"^<!--\s*figure:\s*(?P<glob>\S+)\s*-->\s*$")
_IMAGE = re.compile(r"^!\[[^\]]*\]\((?P<path>[^)]+)\)")
_SECONDS = re.compile(r"\b\d+(?:\.\d+)?(?= s\b)")


class DocRunError(RuntimeError):
    """A quoted command or snippet failed in a way the page does not show."""


@dataclass
class Block:
    lang: str
    first: int  # index of the first line inside the fence
    last: int   # index of the closing fence
    text: str
    output: re.Match | None = None
    figure: re.Match | None = None


@dataclass
class Session:
    """The temporary folder the pages run in, and the outputs captured so far."""
    folder: Path
    commands: dict[str, str] = field(default_factory=dict)

    def run(self, argv: list[str], what: str) -> subprocess.CompletedProcess:
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])),
                   PYTHONUNBUFFERED="1", COLUMNS="100")
        proc = subprocess.run(argv, cwd=self.folder, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True)
        if "Traceback (most recent call last)" in proc.stdout:
            raise DocRunError(f"{what} failed:\n{proc.stdout}")
        return proc

    def command(self, line: str, where: str) -> str:
        """Run one ``quasistatic ...`` line; its output (a documented error included)."""
        words = shlex.split(line, comments=True)
        if any(w in {"|", ">", ">>", "&&", ";", "||", "&"} for w in words):
            raise DocRunError(f"{where}: `{line}`: only plain command lines are run")
        key = shlex.join(words[1:])
        out = self.run([sys.executable, "-m", "quasistatic.cli", *words[1:]], f"{where}: `{line}`").stdout
        self.commands[key] = out.rstrip("\n")
        return self.commands[key]

    def lookup(self, line: str, where: str) -> str:
        key = shlex.join(shlex.split(line, comments=True)[1:])
        return self.commands[key] if key in self.commands else self.command(line, where)

    def python(self, code: str, where: str) -> str:
        proc = self.run([sys.executable, "-c", code], f"{where}: Python block")
        if proc.returncode:
            raise DocRunError(f"{where}: Python block exited with {proc.returncode}:\n{proc.stdout}")
        return proc.stdout.rstrip("\n")


def blocks(lines: list[str]) -> list[Block]:
    """The fenced blocks of a page, with the marker (if any) of the last non-blank line before each."""
    out, k = [], 0
    while k < len(lines):
        fence = _FENCE.match(lines[k])
        if not fence:
            k += 1
            continue
        end = next((j for j in range(k + 1, len(lines)) if lines[j].startswith("```")), None)
        if end is None:
            raise DocRunError(f"unclosed code block at line {k + 1}")
        before = next((lines[j] for j in range(k - 1, -1, -1) if lines[j].strip()), "")
        out.append(Block(fence.group(1).lower(), k + 1, end, "\n".join(lines[k + 1:end]),
                         output=_OUTPUT.match(before.strip())))
        k = end + 1
    return out


def normalise(text: str) -> str:
    """``text`` with its timings replaced by ``<s>`` (see the module docstring)."""
    out, timed = [], False
    for line in text.splitlines():
        if not line.strip():
            timed = False
        elif timed:
            line = re.sub(r"\d+(?:\.\d+)?$", "<s>", line.rstrip())
        if line.rstrip().endswith("(s)"):
            timed = True
        out.append(_SECONDS.sub("<s>", line))
    return "\n".join(out)


def select(text: str, start: str | None, stop: str | None = None) -> str:
    """The lines of ``text`` from the first matching ``start`` to the next blank one or, with
    ``stop``, to the next one matching it (excluded); all of ``text`` without ``start``."""
    if not start:
        return text
    lines = text.splitlines()
    first = next((k for k, line in enumerate(lines) if re.search(start, line)), None)
    if first is None:
        raise DocRunError(f"no line matching {start!r} in the output:\n{text}")
    ends = (k for k in range(first + 1, len(lines)) if (re.search(stop, lines[k]) if stop else not lines[k].strip()))
    end = next(ends, len(lines))
    return "\n".join(lines[first:end])


def run_page(name: str, session: Session) -> tuple[list[str], list[tuple[Block, str]], list[tuple[Path, Path]]]:
    """Run page ``name`` in ``session``: its lines, (block, regenerated text) of each marked block and
    (made file, image path) of each figure marker."""
    path, runs = PAGES[name]
    lines = (ROOT / path).read_text(encoding="utf-8").splitlines()
    generated, figures, last = [], [], None
    for block in blocks(lines):
        where = f"{path}:{block.first}"
        if runs and block.lang in SHELL:
            outs = [session.command(line.strip(), where) for line in block.text.splitlines()
                    if line.strip() and Path(shlex.split(line)[0]).name == "quasistatic"]
            last = "\n".join(outs)
        elif runs and block.lang == "python":
            last = session.python(block.text, where)
        elif block.output is not None and block.lang == "text":
            m = block.output
            if not m["cmd"] and last is None:
                raise DocRunError(f"{where}: output marker {m['name']!r} names no command and follows no code block")
            text = session.lookup(m["cmd"], where) if m["cmd"] else last
            generated.append((block, select(text, m["start"], m["stop"])))
    for k, line in enumerate(lines):
        fig = _FIGURE.match(line.strip())
        if fig:
            image = _IMAGE.match(lines[k + 1].strip()) if k + 1 < len(lines) else None
            if image is None:
                raise DocRunError(f"{path}:{k + 1}: a figure marker must precede an image line ![...](PATH)")
            made = sorted(session.folder.glob(fig["glob"]))
            if not made:
                raise DocRunError(f"{path}:{k + 1}: the commands made no file {fig['glob']}")
            figures.append((made[0], (ROOT / path).parent / image["path"]))
    return lines, generated, figures


def rewrite(lines: list[str], generated: list[tuple[Block, str]]) -> list[str]:
    """``lines`` with each generated block replaced by its new text, unless only timings differ."""
    lines = list(lines)
    for block, new in reversed(generated):  # from the last block up: the earlier line indices stay valid
        if normalise(block.text) != normalise(new):
            lines[block.first:block.last] = new.splitlines()
    return lines


def first_difference(path: str, block: Block, name: str, new: str) -> str:
    old_lines, new_lines = normalise(block.text).splitlines(), normalise(new).splitlines()
    for k in range(max(len(old_lines), len(new_lines))):
        a = old_lines[k] if k < len(old_lines) else "<end of block>"
        b = new_lines[k] if k < len(new_lines) else "<end of block>"
        if a != b:
            return (f"{path}:{block.first + k + 1}: block {name!r} differs from a fresh run\n"
                    f"  page:  {a}\n  fresh: {b}")
    return ""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="compare with the pages, write nothing")
    parser.add_argument("--pages", default=",".join(PAGES),
                        help=f"comma-separated subset of {', '.join(PAGES)} (default all)")
    args = parser.parse_args(argv)
    chosen = [p.strip() for p in args.pages.split(",") if p.strip()]
    unknown = [p for p in chosen if p not in PAGES]
    if unknown:
        parser.error(f"--pages: unknown page(s) {', '.join(unknown)}; choose among {', '.join(PAGES)}")
    todo = [p for p in PAGES if p in chosen or any(p in NEEDS.get(c, ()) for c in chosen)]
    differences = []
    with tempfile.TemporaryDirectory(prefix="quasistatic-docs-") as tmp:
        session = Session(Path(tmp))
        (session.folder / "tests").symlink_to(ROOT / "tests", target_is_directory=True)
        for name in todo:
            print(f"running {PAGES[name][0]} ...", file=sys.stderr)
            lines, generated, figures = run_page(name, session)
            if name not in chosen:
                continue
            path = PAGES[name][0]
            for block, new in generated:
                if normalise(block.text) == normalise(new):
                    continue
                differences.append(first_difference(path, block, block.output["name"], new))
            if args.check:
                continue
            (ROOT / path).write_text("\n".join(rewrite(lines, generated)) + "\n", encoding="utf-8")
            for made, image in figures:
                shutil.copyfile(made, image)
    for d in differences:
        print(d)
    if args.check and differences:
        print(f"{len(differences)} generated block(s) out of date; regenerate with "
              "`.venv/bin/python docs/regenerate_outputs.py` (or `make docs`)")
        return 1
    if not args.check:
        print(f"{len(differences)} generated block(s) rewritten" if differences else "all generated blocks up to date")
    return 0


if __name__ == "__main__":
    sys.exit(main())
