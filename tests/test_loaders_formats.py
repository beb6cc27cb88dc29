"""Loaders of the formats without compute names or cells of their own: the column presets of
LAMMPS local dumps, headed plain text with ids, HOOMD-blue GSD, LAMMPS binary restarts, and
the warning on coarse positions."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

import loaders
from loaders.lammps_local import PRESETS
from quasistatic.cli import main
from quasistatic.errors import FileFormatError

DATA = Path(__file__).parent / "data"


def _forces_equal(a, b):
    for f in ("i", "j", "image", "normal_force", "tangential_force"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


def _local_with_columns(src: Path, dst: Path, keep: list[int], names: list[str]) -> Path:
    """``src`` (a local dump) with only its columns ``keep``, named ``names``."""
    out = []
    lines = src.read_text().splitlines()
    k = 0
    while k < len(lines):
        ln = lines[k]
        out.append(ln if not ln.startswith("ITEM: ENTRIES") else "ITEM: ENTRIES " + " ".join(names))
        if ln.startswith("ITEM: NUMBER OF ENTRIES"):
            n = int(lines[k + 1])
        if ln.startswith("ITEM: ENTRIES"):
            for row in lines[k + 1:k + 1 + n]:
                tok = row.split()
                out.append(" ".join(tok[c] for c in keep))
            k += n
        k += 1
    dst.write_text("\n".join(out) + "\n")
    return dst


# ------------------------------------------------------------------ column presets ---
def test_granular_preset_reads_the_lammps_sample():
    p = loaders.read(DATA / "hm.dump")
    named = loaders.read_forces(DATA / "hm.local", p)  # the compute IDs of lammps_hm.in
    _forces_equal(loaders.read_forces(DATA / "hm.local", p, columns="granular"), named)
    _forces_equal(loaders.read_forces(DATA / "hm.local", p, columns="id1,id2,fn,ftx,fty,ftz,dx,dy,dz"), named)


def test_granular_preset_with_dist_column(tmp_path):
    """patom1 patom2 dist force p1 p2 p3 p10 p11 p12: the dist column is skipped."""
    p = loaders.read(DATA / "hm.dump")
    lines = (DATA / "hm.local").read_text().splitlines()
    out = []
    for ln in lines:
        tok = ln.split()
        if ln.startswith("ITEM: ENTRIES"):
            ln = "ITEM: ENTRIES c_a[1] c_a[2] c_b[1] c_b[2] c_b[3] c_b[4] c_b[5] c_b[6] c_b[7] c_b[8]"
        elif len(tok) == 9:
            dist = np.linalg.norm([float(t) for t in tok[6:9]])
            ln = " ".join([*tok[:2], repr(dist), *tok[2:]])
        out.append(ln)
    f = tmp_path / "dist.local"
    f.write_text("\n".join(out) + "\n")
    _forces_equal(loaders.read_forces(f, p, columns="granular"), loaders.read_forces(DATA / "hm.local", p))


def test_gran_history_preset(tmp_path):
    """gran/hertz/history: patom1 patom2 force p1 p2 p3 (no x1 - x2: the minimum image)."""
    p = loaders.read(DATA / "hm.dump")
    f = _local_with_columns(DATA / "hm.local", tmp_path / "gh.local", [0, 1, 2, 3, 4, 5],
                            ["c_p[1]", "c_p[2]", "c_q[1]", "c_q[2]", "c_q[3]", "c_q[4]"])
    cf = loaders.read_forces(f, p, columns="gran-history")
    _forces_equal(cf, loaders.read_forces(DATA / "hm.local", p, columns="id1,id2,fn,ftx,fty,ftz,skip,skip,skip"))


def test_liggghts_preset_reads_the_liggghts_sample():
    p = loaders.read(DATA / "lig.dump", box=DATA / "hm.data")
    _forces_equal(loaders.read_forces(DATA / "lig.local", p, columns="liggghts"),
                  loaders.read_forces(DATA / "lig.local", p, columns="id1,id2,skip,fx,fy,fz,skip,skip,skip,ftx,fty,ftz"))


def test_preset_column_count_mismatch_names_file_and_line():
    p = loaders.read(DATA / "hm.dump")
    with pytest.raises(FileFormatError, match=r"hm\.local, line 9: columns=liggghts: the preset fits 12 columns, "
                                              r"the file has 9"):
        loaders.read_forces(DATA / "hm.local", p, columns="liggghts")
    with pytest.raises(FileFormatError, match=r"hm\.local, line 9: columns=gran-history: the preset fits 6 or 7"):
        loaders.read_forces(DATA / "hm.local", p, columns="gran-history")


def test_presets_in_cli_help_and_docs(capsys):
    with pytest.raises(SystemExit):
        main(["info", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    doc = (DATA.parent.parent / "docs" / "loaders.md").read_text()
    for name in PRESETS:
        assert name in help_text
        assert f"| `{name}` |" in doc


def test_preset_from_the_cli(capsys):
    code = main(["info", str(DATA / "lig.dump"), "--box", str(DATA / "hm.data"), "--forces", str(DATA / "lig.local"),
                 "--columns", "liggghts", "--json"])
    assert code == 0 and "216" in capsys.readouterr().out
