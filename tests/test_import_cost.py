"""The command line starts without loading the heavy libraries (measured in benchmarks, bounded here by
the set of modules imported, not by a time)."""

import subprocess
import sys

HEAVY = ("scipy", "h5py", "numba", "matplotlib", "networkx", "pyamg", "sksparse", "dask", "distributed")


def _imported_after(code: str) -> set[str]:
    probe = code + "\nimport sys\nprint(' '.join(sorted({m.split('.')[0] for m in sys.modules})))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=True)
    return set(out.stdout.split())


def test_help_and_the_parser_load_no_heavy_library():
    loaded = _imported_after("import quasistatic.cli as c\nc.build_parser().format_help()")
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))


def test_the_package_loads_no_heavy_library():
    loaded = _imported_after("import quasistatic\nquasistatic.Packing, quasistatic.find_contacts")
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))


def test_a_verb_loads_what_it_needs():
    loaded = _imported_after("import quasistatic as qs\nqs.elastic_tensor")
    assert "scipy" in loaded  # the check above can fail: the probe sees imports
