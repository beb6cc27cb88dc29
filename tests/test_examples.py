"""Every numbered example runs (as a user would run it) and prints the numbers of its reference.

The reference of ``examples/NN_name.py`` is ``examples/expected/NN_name.txt``, its output
when it was last checked.  Text must match exactly; a number may differ from the reference
by two units of its last printed digit (rounding of the last digit across BLAS builds), no
more.  An example whose output legitimately changes gets its reference rewritten, in the
same commit: ``python examples/NN_name.py > examples/expected/NN_name.txt``.
"""

import re
import runpy
from pathlib import Path

import pytest

ROOT = Path(__file__).parent.parent / "examples"
EXAMPLES = sorted(ROOT.glob("[0-9][0-9]_*.py"))
NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


def _unit(token: str) -> float:
    """One unit of the last printed digit of ``token`` (e.g. 0.001 for '38.729', 1e6 for '1.493e+09')."""
    mant, _, exp = token.lower().partition("e")
    decimals = len(mant.split(".")[1]) if "." in mant else 0
    return 10.0 ** (-decimals + (int(exp) if exp else 0))


def compare(out: str, expected: str) -> list[str]:
    """Differences between an example's output and its reference (empty when they agree)."""
    problems = []
    got, want = out.strip().splitlines(), expected.strip().splitlines()
    if len(got) != len(want):
        return [f"{len(got)} lines printed, {len(want)} in the reference"]
    for k, (g, w) in enumerate(zip(got, want), 1):
        if NUMBER.sub("#", g) != NUMBER.sub("#", w):
            problems.append(f"line {k}: text differs: {g!r} vs {w!r}")
            continue
        for a, b in zip(NUMBER.findall(g), NUMBER.findall(w)):
            if abs(float(a) - float(b)) > 2 * _unit(b) * (1 + 1e-6):  # slack: rounding of the subtraction
                problems.append(f"line {k}: {a} where the reference has {b}")
    return problems


def test_every_example_has_a_reference():
    assert EXAMPLES
    for path in EXAMPLES:
        assert (ROOT / "expected" / f"{path.stem}.txt").is_file(), f"{path.name}: no reference in examples/expected/"


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_example_prints_its_reference(path, capsys):
    runpy.run_path(str(path), run_name="__main__")
    out = capsys.readouterr().out
    problems = compare(out, (ROOT / "expected" / f"{path.stem}.txt").read_text())
    assert not problems, f"{path.name}:\n" + "\n".join(problems)


def test_the_comparison_has_teeth():
    ref = "C44 static = 38.729250 MPa, from the probe = 38.729250 MPa"
    assert compare(ref.replace("38.729250 MPa,", "38.729252 MPa,"), ref) == []
    assert compare(ref.replace("38.729250 MPa,", "38.729253 MPa,"), ref)  # three units: refused
    assert compare(ref.replace("probe", "test"), ref)
    assert compare("G=7.789e+07 Pa", "G=7.791e+07 Pa") == [] and compare("G=7.786e+07 Pa", "G=7.789e+07 Pa")
