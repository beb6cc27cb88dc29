"""The outputs quoted in README.md, docs/quickstart.md and docs/howto.md are those of the build.

docs/regenerate_outputs.py re-runs the quoted commands and snippets and compares (``--check``)
or rewrites the ```text blocks marked ``<!-- output: NAME -->``. By default the quickstart is
checked (seconds: lattices only); the whole set, with the MD of the how-tos and
``quasistatic demo``, is a slow test.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parent.parent / "docs"


@pytest.fixture(scope="module")
def regen():
    spec = importlib.util.spec_from_file_location("_docs_regenerate_outputs", DOCS / "regenerate_outputs.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


PAGE = """intro
```sh
quasistatic lattice fcc -o fcc.h5
```

<!-- output: made -->
```text
wrote fcc.h5
```

```text
hand-written
```
<!-- output: table $ quasistatic demo ; from ^state -->
```text
state  MD CPU (s)
    A          22
```
"""


def test_markers_name_the_generated_blocks_only(regen):
    found = regen.blocks(PAGE.splitlines())
    assert [b.lang for b in found] == ["sh", "text", "text", "text"]
    assert [b.output and b.output["name"] for b in found] == [None, "made", None, "table"]
    assert found[3].output["cmd"] == "quasistatic demo" and found[3].output["start"] == "^state"


def test_rewrite_leaves_hand_written_blocks_and_timings_alone(regen):
    lines = PAGE.splitlines()
    made, hand, table = regen.blocks(lines)[1:]
    new = regen.rewrite(lines, [(made, "wrote fcc.h5: fcc lattice"), (table, "state  MD CPU (s)\n    A          31")])
    assert "wrote fcc.h5: fcc lattice" in new and "hand-written" in new
    assert "    A          22" in new  # only the timing differed: the block is kept as it was
    new = regen.rewrite(lines, [(table, "state  MD CPU (s)\n    B          31")])
    assert "    B          31" in new and "wrote fcc.h5" in new


def test_timings_are_normalised(regen):
    assert regen.normalise("solver cholmod, nnz(L) = 445243, 0.252 s") == regen.normalise(
        "solver cholmod, nnz(L) = 445243, 1.5 s")
    assert regen.normalise("V_S = 512.47 m/s") == "V_S = 512.47 m/s"
    table = "state  Phi  MD CPU (s)\n-----  ---  ----------\n    A  0.63          22\n\n  A  0.63  22"
    assert regen.normalise(table).splitlines()[2].endswith("<s>")
    assert regen.normalise(table).splitlines()[4].endswith("22")  # after the table: not a timing column


def test_select_keeps_the_lines_between_the_markers(regen):
    out = "preparing ...\nstate  z*\n    A  6.0\n(note)\nwriting ...\n\nreport: x"
    assert regen.select(out, "^state") == "state  z*\n    A  6.0\n(note)\nwriting ..."
    assert regen.select(out, "^state", "^writing") == "state  z*\n    A  6.0\n(note)"
    with pytest.raises(regen.DocRunError, match="no line matching"):
        regen.select(out, "^nothing")


def test_check_names_the_first_differing_line(regen):
    lines = PAGE.splitlines()
    made = regen.blocks(lines)[1]
    message = regen.first_difference("page.md", made, "made", "wrote bcc.h5")
    assert "page.md:8" in message and "page:  wrote fcc.h5" in message and "fresh: wrote bcc.h5" in message


def test_quickstart_outputs_are_those_of_the_build(regen, capsys):
    status = regen.main(["--pages", "quickstart", "--check"])
    assert status == 0, capsys.readouterr().out


@pytest.mark.slow  # runs every quoted command and snippet: MD compression of howto and `quasistatic demo` (minutes)
def test_all_quoted_outputs_are_those_of_the_build(regen, capsys):
    status = regen.main(["--check"])
    assert status == 0, capsys.readouterr().out
