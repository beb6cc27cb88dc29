"""Optional dependencies: without one, its feature says which pip extra brings it; the rest works."""

import subprocess
import sys

import pytest

from quasistatic.errors import MissingDependencyError
from quasistatic.optional import EXTRAS, require


def _run_without(module: str, code: str) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter in which ``import module`` fails."""
    block = f"import sys; sys.modules[{module!r}] = None\n"
    return subprocess.run([sys.executable, "-c", block + code], capture_output=True, text=True, timeout=120)


def test_require_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "networkx", None)
    with pytest.raises(MissingDependencyError, match=r"pip install 'quasistatic\[network\]'"):
        require("networkx")
    assert require("json").dumps([1]) == "[1]"


@pytest.mark.parametrize("module, argv", [
    ("networkx", ["network", "{f}"]),
    ("matplotlib", ["texture", "{f}", "--plot", "{d}/t.png"]),
    ("numba", ["prepare", "--state", "D", "--n", "20", "-o", "{d}/p.h5"]),
    ("petsc4py", ["moduli", "{f}", "--solver", "petsc"]),
    ("mpi4py", ["moduli", "{f}", "--solver", "petsc"]),
])
def test_a_command_without_its_dependency_says_which_extra(tmp_path, module, argv):
    from quasistatic.io import save
    from quasistatic.lattices import lattice

    f = tmp_path / "x.h5"
    save(f, lattice("fcc", 2, 1e-3, 1e-5))
    args = [a.format(f=f, d=tmp_path) for a in argv]
    r = _run_without(module, f"from quasistatic.cli import main; sys.exit(main({args!r}))")
    assert r.returncode == 2, r.stderr
    extra = EXTRAS[module][0]
    how = extra if extra.startswith("make ") else f"pip install 'quasistatic[{extra}]'"
    assert how in r.stderr and "Traceback" not in r.stderr
    assert r.stderr.count("\n") == 1


def test_the_static_method_needs_none_of_them(tmp_path):
    from quasistatic.io import save
    from quasistatic.lattices import lattice

    f = tmp_path / "x.h5"
    save(f, lattice("fcc", 2, 1e-3, 1e-5))
    code = ("import sys\nfor m in ('numba', 'matplotlib', 'networkx', 'pyamg'): sys.modules[m] = None\n"
            f"from quasistatic.cli import main\nsys.exit(main(['moduli', {str(f)!r}, '--json']))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert '"shear_modulus"' in r.stdout
