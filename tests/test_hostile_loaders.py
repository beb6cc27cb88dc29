"""Hostile input files: each is refused with a typed error naming the file (and the line),
or read exactly, or read with an explicit warning; never misread, never changed.

Every case is a small file crafted under tmp_path from the real LAMMPS / LIGGGHTS / YADE
samples of tests/data (or written by the loaders), run through the CLI in-process
(``quasistatic info/convert/moduli/classify ...``: exit status 2 and a one-line message
holding the case's key words) or through the loader call (exception type and key words).
Every input file must be byte-identical afterwards.  The random corruptions of
tests/test_loaders_fuzz.py and the line-by-line errors of tests/test_loaders_errors.py belong
to the same suite.
"""

from __future__ import annotations

import hashlib
import json
import re
import subprocess
import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import loaders
from quasistatic.classify import REFERENCE_PATH, ReferenceTable
from quasistatic.cli import main
from quasistatic.errors import FileFormatError, InputError

DATA = Path(__file__).parent / "data"
BOM = b"\xef\xbb\xbf"


# ----------------------------------------------------------------------------- crafting
def sample(name: str) -> list[str]:
    return (DATA / name).read_text().splitlines()


def put(tmp: Path, name: str, lines, newline: bool = True) -> Path:
    path = tmp / name
    path.write_text("\n".join(lines) + ("\n" if newline else ""))
    return path


def put_bytes(tmp: Path, name: str, data: bytes) -> Path:
    path = tmp / name
    path.write_bytes(data)
    return path


def copy(tmp: Path, name: str) -> Path:
    return put_bytes(tmp, name, (DATA / name).read_bytes())


# hm.dump: 1 TIMESTEP, 2 step, 3 NUMBER OF ATOMS, 4 216, 5 BOX BOUNDS, 6-8 bounds, 9 ATOMS header
# (id type radius mass x y z ...), rows at lines 10..225.  hm.local: the same header with ENTRIES,
# columns c_ids[1] c_ids[2] c_fn c_ft[1..3] c_del[1..3], 481 rows at lines 10..490.
def dump_rows(edit: Callable[[list[str]], list[str]]) -> list[str]:
    ln = sample("hm.dump")
    return ln[:9] + edit(ln[9:])


def local_with(rows: list[str]) -> list[str]:
    ln = sample("hm.local")
    return ln[:3] + [str(len(rows))] + ln[4:9] + rows


def local_rows() -> list[str]:
    return sample("hm.local")[9:]


def reversed_pair(row: str) -> str:
    """The same contact seen from atom 2: ids swapped, force on the other atom, x2 - x1."""
    t = row.split()
    neg = [repr(-float(v)) for v in t[3:]]
    return " ".join([t[1], t[0], t[2]] + neg)


def yade_interactions_with(rows_edit) -> list[str]:
    ln = sample("yade_interactions.txt")
    k = next(a for a, s in enumerate(ln) if not s.startswith("#"))
    return ln[:k] + rows_edit(ln[k:])


def yade_reversed(row: str) -> str:
    t = row.split("\t")
    return "\t".join([t[1], t[0]] + [repr(-float(v)) for v in t[2:5]] + [t[5]] + [repr(-float(v)) for v in t[6:9]])


def set_field(row: str, k: int, value: str) -> str:
    t = row.split()
    t[k] = value
    return " ".join(t)


def fixed_width_plain(tmp: Path, name: str, newline: bool = True) -> Path:
    """hm.dump as a plain file of fixed-width numbers (%.9e), as numpy.savetxt writes them."""
    p = loaders.read(DATA / "hm.dump")
    rows = [" ".join(f"{v:.9e}" for v in (*x, r)) for x, r in zip(p.positions, p.radii)]
    return put(tmp, name, [f"# box {float(p.box.lengths[0])!r}", *rows], newline)


def fixed_width_xyz(tmp: Path, name: str, newline: bool = True) -> Path:
    """hm.dump as extended XYZ with ASE's fixed-width columns (%16.8f, in mm)."""
    p = loaders.read(DATA / "hm.dump")
    lat = " ".join(repr(float(v) * 1e3) for v in p.box.matrix.T.ravel())
    rows = ["G " + "".join(f"{v * 1e3:16.8f}" for v in (*x, r)) for x, r in zip(p.positions, p.radii)]
    return put(tmp, name, [str(p.n), f'Lattice="{lat}" Properties=species:S:1:pos:R:3:radius:R:1 pbc="T T T"', *rows],
               newline)


def table_text(edit=None) -> str:
    d = json.loads(REFERENCE_PATH.read_text())
    if edit:
        edit(d)
    return json.dumps(d)


# ----------------------------------------------------------------------------- the cases
@dataclass
class Case:
    """A hostile file (made by ``make(tmp) -> {name: path}``), the command run on it
    (``argv``: ``{name}`` replaced by the paths), and what must come out."""

    id: str
    make: Callable[[Path], dict]
    argv: list
    words: tuple          # key words of the one-line message (case-insensitive), file name included
    line: int | None = None   # the line the message must name
    rc: int = 2
    warning: tuple = ()   # rc 0 cases: key words of the warning line on stderr
    creates: tuple = ()   # outputs a refused command must not leave behind

    def __repr__(self):
        return self.id


def cut_bytes(name: str, n: int):
    return lambda t: {"f": put_bytes(t, name, (DATA / name).read_bytes()[:-n])}


CASES = [
    # 1. --radius with a dump that has radii: refused (it would be ignored, or replace the file's radii)
    Case("radius-with-radius-column", lambda t: {"f": copy(t, "hm.dump")}, ["info", "{f}", "--radius", "5e-4"],
         ("hm.dump", "radius", "column", "drop --radius"), line=9),
    Case("radius-with-radius-column-convert", lambda t: {"f": copy(t, "hm.dump")},
         ["convert", "{f}", "--radius", "5e-4", "-o", "{f}.h5"], ("hm.dump", "radius="), line=9, creates=("{f}.h5",)),
    Case("radius-with-diameter-column", lambda t: {"f": copy(t, "hm_compress.dump")},
         ["info", "{f}", "--radius", "5e-4"], ("hm_compress.dump", "'diameter' column")),
    Case("radius-negative", lambda t: {"f": put(t, "nor.dump", sample("hm.dump")[:8] + ["ITEM: ATOMS id type x y z"] + [
        " ".join(r.split()[:2] + r.split()[4:7]) for r in sample("hm.dump")[9:]])},
         ["info", "{f}", "--radius=-5e-4"], ("radius=", "positive")),
    # 2. duplicate contact pairs in a force file: the file, the line, the pair
    Case("local-pair-twice", lambda t: {"d": copy(t, "hm.dump"), "f": put(t, "dup.local", local_with(
        local_rows() + [local_rows()[7]]))},
         ["info", "{d}", "--forces", "{f}"], ("dup.local", "listed twice", "lines 17 and 491"), line=491),
    Case("local-pair-twice-reversed", lambda t: {"d": copy(t, "hm.dump"), "f": put(t, "rev.local", local_with(
        local_rows()[:3] + [reversed_pair(local_rows()[1])] + local_rows()[3:]))},
         ["convert", "{d}", "--forces", "{f}", "-o", "{d}.h5"], ("rev.local", "listed twice", "lines 11 and 13"), line=13,
         creates=("{d}.h5",)),
    Case("yade-pair-twice-reversed", lambda t: {"s": copy(t, "yade_spheres.txt"), "f": put(
        t, "yi.txt", yade_interactions_with(lambda r: r + [yade_reversed(r[0])]))},
         ["info", "{s}", "--forces", "{f}"], ("yi.txt", "listed twice", "lines 5 and 335"), line=335),
    # 3. a force file that covers only part of the contacts: refused below 95 %
    Case("local-half", lambda t: {"d": copy(t, "hm.dump"), "f": put(t, "half.local", local_with(local_rows()[:240]))},
         ["info", "{d}", "--forces", "{f}"], ("half.local", "240 of the 481 contacts", "241 missing", "95%")),
    Case("yade-half", lambda t: {"s": copy(t, "yade_spheres.txt"), "f": put(
        t, "yh.txt", yade_interactions_with(lambda r: r[::2]))},
         ["info", "{s}", "--forces", "{f}"], ("yh.txt", "165 of the 330 contacts")),
    Case("yade-no-interactions", lambda t: {"s": copy(t, "yade_spheres.txt"), "f": put(
        t, "y0.txt", yade_interactions_with(lambda r: []))},
         ["info", "{s}", "--forces", "{f}"], ("y0.txt", "0 of the 330 contacts")),
    Case("local-one-missing-warns", lambda t: {"d": copy(t, "hm.dump"), "f": put(
        t, "m1.local", local_with(local_rows()[1:]))},
         ["info", "{d}", "--forces", "{f}"], ("m1.local",), rc=0, warning=("m1.local", "480 of the 481", "1 missing")),
    Case("box-option-replaces-the-file-cell-warns", lambda t: {"f": fixed_width_plain(t, "p.txt")},
         ["info", "{f}", "--box", "0.0065"], ("p.txt",), rc=0, warning=("p.txt", "replaces the different cell", "line 1")),
    Case("box-option-replaces-the-yade-cell-warns", lambda t: {"f": copy(t, "yade_spheres.txt")},
         ["info", "{f}", "--box", "0.00521", "0.00519", "0.00521"], ("yade_spheres.txt",), rc=0,
         warning=("replaces the different cell", "line 3")),
    Case("hdf5-given-as-forces", lambda t: {"d": copy(t, "hm.dump"),
                                            "f": (lambda h: (loaders.write(h, _hm(), format="quasistatic"), h)[1])(
                                                t / "hm.local")},
         ["info", "{d}", "--forces", "{f}"], ("hm.local", "quasistatic hdf5 file, not a force file")),
    # 4. cut in the middle of the last number (no final end-of-line)
    Case("dump-cut-mid-number", cut_bytes("hm.dump", 8), ["info", "{f}"],
         ("hm.dump", "end-of-line", "cut short", "'-4.07627829602'"), line=225),
    Case("dump-cut-mid-number-moduli", cut_bytes("hm.dump", 8), ["moduli", "{f}"], ("hm.dump", "end-of-line"), line=225),
    Case("dump-no-final-newline", cut_bytes("hm.dump", 2), ["info", "{f}"], ("hm.dump", "end-of-line", "LAMMPS"),
         line=225),
    Case("local-cut-mid-number", lambda t: {"d": copy(t, "hm.dump"), "f": put_bytes(
        t, "hm.local", (DATA / "hm.local").read_bytes()[:-6])},
         ["info", "{d}", "--forces", "{f}"], ("hm.local", "end-of-line"), line=490),
    Case("data-cut-mid-number", cut_bytes("hm.data", 7), ["convert", "{f}", "-o", "{f}.h5"],
         ("hm.data", "end-of-line", "LAMMPS"), line=446, creates=("{f}.h5",)),
    Case("plain-fixed-width-cut", lambda t: {"f": put_bytes(t, "p.txt", fixed_width_plain(t, "p0.txt").read_bytes()[:-5])},
         ["info", "{f}"], ("p.txt", "shorter than every value", "cut short"), line=217),
    Case("xyz-fixed-width-cut", lambda t: {"f": put_bytes(t, "p.xyz", fixed_width_xyz(t, "p0.xyz").read_bytes()[:-4])},
         ["info", "{f}"], ("p.xyz", "shorter than every value"), line=218),
    # 7. audit: header fields read but not checked, counts, ids, boxes, options
    Case("frame-and-timestep", lambda t: {"f": copy(t, "hm_compress.dump")},
         ["info", "{f}", "--index", "0", "--timestep", "60000"], ("hm_compress.dump", "not both")),
    Case("timestep-twice", lambda t: {"f": put(t, "twice.dump", sample("hm.dump") + sample("hm.dump"))},
         ["info", "{f}", "--timestep", "750000"], ("twice.dump", "appears in 2 frames", "lines 2, 227"), line=227),
    Case("header-item-twice", lambda t: {"f": put(t, "h2.dump", sample("hm.dump")[:4] + sample("hm.dump")[2:])},
         ["info", "{f}"], ("h2.dump", "given twice", "lines 3 and 5"), line=5),
    Case("box-line-with-a-tilt", lambda t: {"f": put(t, "tilt.dump", sample("hm.dump")[:5] + [
        sample("hm.dump")[5] + " 1e-4"] + sample("hm.dump")[6:])},
         ["info", "{f}"], ("tilt.dump", "expected 2 number(s)", "found 3"), line=6),
    Case("units-lj", lambda t: {"f": put(t, "lj.dump", sample("hm.dump")[:2] + ["ITEM: UNITS", "lj"] + sample("hm.dump")[2:])},
         ["info", "{f}"], ("lj.dump", "unknown unit system 'lj'"), line=4),
    Case("dump-id-zero", lambda t: {"f": put(t, "id0.dump", dump_rows(lambda r: [set_field(r[0], 0, "0")] + r[1:]))},
         ["info", "{f}"], ("id0.dump", "atom id 0", "start at 1"), line=10),
    Case("dump-id-twice", lambda t: {"f": put(t, "idd.dump", dump_rows(lambda r: [set_field(r[0], 0, r[1].split()[0])] + r[1:]))},
         ["info", "{f}"], ("idd.dump", "appears twice", "lines 10 and 11"), line=11),
    Case("dump-nan", lambda t: {"f": put(t, "nan.dump", dump_rows(lambda r: r[:3] + [set_field(r[3], 5, "nan")] + r[4:]))},
         ["info", "{f}"], ("nan.dump", "column y", "non-finite"), line=13),
    Case("dump-inf-force",
         lambda t: {"f": put(t, "inf.dump", dump_rows(lambda r: r[:3] + [set_field(r[3], 10, "-inf")] + r[4:]))},
         ["info", "{f}"], ("inf.dump", "column fx", "non-finite"), line=13),
    Case("dump-count-above-rows", lambda t: {"f": put(t, "c.dump", sample("hm.dump")[:3] + ["217"] + sample("hm.dump")[4:])},
         ["info", "{f}"], ("c.dump", "end of file", "expected 217 lines, found 216")),
    Case("dump-count-below-rows", lambda t: {"f": put(t, "c2.dump", sample("hm.dump")[:3] + ["215"] + sample("hm.dump")[4:])},
         ["info", "{f}"], ("c2.dump", "more atom rows"), line=225),
    Case("dump-zero-length-box", lambda t: {"f": put(t, "z.dump", sample("hm.dump")[:6] + [
        "0.5 0.5"] + sample("hm.dump")[7:])},
         ["info", "{f}"], ("z.dump", "yhi must exceed ylo"), line=7),
    Case("dump-frame-without-atoms", lambda t: {"f": put(t, "fa.dump", sample("hm.dump")[:8] + sample("hm.dump"))},
         ["info", "{f}", "--index", "0"], ("fa.dump", "inside the header")),
    Case("radius-and-diameter-disagree", lambda t: {"f": put(t, "rd.dump", sample("hm.dump")[:8] + [
        sample("hm.dump")[8] + " diameter"] + [r + " " + repr(2 * float(r.split()[2])) for r in sample("hm.dump")[9:12]]
        + [r + " 0.001" for r in sample("hm.dump")[12:]])},
         ["info", "{f}"], ("rd.dump", "radius and diameter disagree"), line=14),
    Case("data-type-out-of-range", lambda t: {"f": put(t, "ty.data", sample("hm.data")[:12] + [
        set_field(sample("hm.data")[12], 1, "3")] + sample("hm.data")[13:])},
         ["info", "{f}"], ("ty.data", "atom type 3 outside 1..2", "line 4"), line=13),
    Case("data-image-flag-not-integer", lambda t: {"f": put(t, "im.data", sample("hm.data")[:12] + [
        set_field(sample("hm.data")[12], 8, "0.5")] + sample("hm.data")[13:])},
         ["info", "{f}"], ("im.data", "image flags"), line=13),
    Case("data-id-negative", lambda t: {"f": put(t, "neg.data", sample("hm.data")[:12] + [
        set_field(sample("hm.data")[12], 0, "-5")] + sample("hm.data")[13:])},
         ["info", "{f}"], ("neg.data", "atom id -5", "start at 1"), line=13),
    Case("data-units-unknown", lambda t: {"f": put(t, "u.data", [sample("hm.data")[0] + ", units = furlong"]
                                                 + sample("hm.data")[1:])},
         ["info", "{f}"], ("u.data", "unknown unit system 'furlong'"), line=1),
    Case("plain-duplicated-line", lambda t: {"f": put(t, "dup.txt", (lambda ln: ln[:5] + [ln[3]] + ln[5:])(
        fixed_width_plain(t, "p0.txt").read_text().splitlines()))},
         ["info", "{f}"], ("dup.txt", "same place", "lines 4 and 6"), line=6),
    Case("plain-second-origin", lambda t: {"f": put(t, "o.txt", ["# origin 0 0 0", "# origin 1e-3 0 0"] +
                                                    fixed_width_plain(t, "p0.txt").read_text().splitlines())},
         ["info", "{f}"], ("o.txt", "second origin line", "first at line 1"), line=2),
    Case("plain-column-named-twice", lambda t: {"f": put(t, "cn.txt", (lambda ln: [ln[0], "x y y r"] + ln[1:])(
        fixed_width_plain(t, "p0.txt").read_text().splitlines()))},
         ["info", "{f}"], ("cn.txt", "column 'y' named twice"), line=2),
    Case("plain-r-and-d-disagree", lambda t: {"f": put(t, "rd.txt", (lambda ln: [ln[0], "x y z r d"] + [
        r + " 1e-3" for r in ln[1:]])(fixed_width_plain(t, "p0.txt").read_text().splitlines()))},
         ["info", "{f}"], ("rd.txt", "columns r and d disagree", "(0.0006 and 0.001)"), line=3),
    Case("plain-degenerate-box", lambda t: {"f": put(t, "db.txt", ["# box 1 0 0 2 0 0 0 0 1"] +
                                                     fixed_width_plain(t, "p0.txt").read_text().splitlines()[1:])},
         ["info", "{f}"], ("db.txt", "non-degenerate"), line=1),
    Case("xyz-key-twice", lambda t: {"f": put(t, "k2.xyz", (lambda ln: [ln[0], ln[1] + ' Lattice="1 0 0 0 1 0 0 0 1"'] + ln[2:])(
        fixed_width_xyz(t, "p0.xyz").read_text().splitlines()))},
         ["info", "{f}"], ("k2.xyz", "'lattice' given twice"), line=2),
    Case("xyz-more-rows-than-count", lambda t: {"f": put(t, "mr.xyz", (lambda ln: ln + [ln[-1]])(
        fixed_width_xyz(t, "p0.xyz").read_text().splitlines()))},
         ["info", "{f}"], ("mr.xyz", "more rows than the 216"), line=219),
    Case("yade-cell-twice", lambda t: {"f": put(t, "c2.txt", (lambda ln: ln[:3] + [ln[2].replace("0.0052", "0.0062")] + ln[3:])(
        sample("yade_spheres.txt")))},
         ["info", "{f}"], ("c2.txt", "'# hSize' given twice", "lines 3 and 4"), line=4),
    Case("yade-id-negative", lambda t: {"f": put(t, "yn.txt", (lambda ln: ln[:5] + [ln[5].replace("0\t", "-1\t", 1)] + ln[6:])(
        sample("yade_spheres.txt")))},
         ["info", "{f}"], ("yn.txt", "body id -1", "start at 0"), line=6),
    Case("columns-without-forces", lambda t: {"f": copy(t, "hm.dump")}, ["info", "{f}", "--columns", "id1,id2,fn"],
         ("--columns", "no --forces")),
    Case("force-on-without-forces", lambda t: {"f": copy(t, "hm.dump")}, ["convert", "{f}", "--force-on", "2", "-o", "{f}.h5"],
         ("--force-on", "no --forces"), creates=("{f}.h5",)),
    # 6. classify --table on what is not a table
    Case("table-binary", lambda t: {"d": copy(t, "hm.dump"), "f": put_bytes(t, "t.bin", bytes(range(256)) * 4)},
         ["classify", "{d}", "--table", "{f}"], ("t.bin", "binary data", "NUL")),
    Case("table-not-utf8", lambda t: {"d": copy(t, "hm.dump"), "f": put_bytes(
        t, "t.json", table_text().replace('"A"', '"\u00c9"').encode("latin-1"))},
         ["classify", "{d}", "--table", "{f}"], ("t.json", "not utf-8", "byte 0xc9")),
    Case("table-random-bytes", lambda t: {"d": copy(t, "hm.dump"), "f": put_bytes(
        t, "r.json", bytes(np.random.default_rng(3).integers(128, 256, 2000, dtype=np.uint8)))},
         ["classify", "{d}", "--table", "{f}"], ("r.json", "not utf-8")),
    Case("table-not-json", lambda t: {"d": copy(t, "hm.dump"), "f": put(t, "t.csv", ["state,phi", "A,0.6"])},
         ["classify", "{d}", "--table", "{f}"], ("t.csv", "not a JSON reference table", "line 1")),
    Case("table-json-list", lambda t: {"d": copy(t, "hm.dump"), "f": put(t, "l.json", ["[1, 2, 3]"])},
         ["classify", "{d}", "--table", "{f}"], ("l.json", "expected a JSON object")),
    Case("table-key-twice", lambda t: {"d": copy(t, "hm.dump"), "f": put(
        t, "k.json", [table_text().replace('"material": {', '"material": {"young": 1e9, ', 1)])},
         ["classify", "{d}", "--table", "{f}"], ("k.json", "'young' given twice")),
    Case("table-seed-not-integer", lambda t: {"d": copy(t, "hm.dump"), "f": put(
        t, "s.json", [table_text(lambda d: d["samples"][2].update(seed=1.5))])},
         ["classify", "{d}", "--table", "{f}"], ("s.json", "samples[2].seed = 1.5", "not an integer")),
    Case("table-material-text", lambda t: {"d": copy(t, "hm.dump"), "f": put(
        t, "m.json", [table_text(lambda d: d["material"].update(young="70 GPa"))])},
         ["classify", "{d}", "--table", "{f}"], ("m.json", "'young' must be a finite number")),
    Case("table-is-a-directory", lambda t: {"d": copy(t, "hm.dump"), "f": t},
         ["classify", "{d}", "--table", "{f}"], ("is a directory",)),
]


def _hashes(paths) -> dict:
    out = {}
    for p in paths:
        p = Path(p)
        if p.is_file():
            out[p] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_cli(case, tmp_path, capsys):
    files = case.make(tmp_path)
    before = _hashes(files.values())
    assert before or case.id == "table-is-a-directory"
    argv = [a.format(**files) for a in case.argv]
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == case.rc, (rc, err)
    assert _hashes(files.values()) == before  # inputs untouched
    if case.rc:
        assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
        assert err.startswith(f"quasistatic {argv[0]}: error: "), err
        msg = err.lower()
        if case.line is not None:
            assert re.search(rf"\bline {case.line}\b", err), err
        for c in case.creates:
            assert not Path(c.format(**files)).exists()
    else:
        warn = [ln for ln in err.splitlines() if ": warning: " in ln]
        assert len(warn) == 1, err
        msg = warn[0].lower()
        assert "packing fraction" in out
    for w in case.words + case.warning:
        assert w.lower() in msg, (w, msg)


def test_cli_entry_point_exit_status(tmp_path):
    """The installed entry point: exit status 2 and one line, no traceback (cut dump)."""
    f = put_bytes(tmp_path, "cut.dump", (DATA / "hm.dump").read_bytes()[:-8])
    r = subprocess.run([sys.executable, "-m", "quasistatic.cli", "info", str(f)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and "cut.dump, line 225" in r.stderr and "Traceback" not in r.stderr


# ----------------------------------------------------------------------------- loader calls
@dataclass
class Call:
    id: str
    make: Callable[[Path], dict]
    call: Callable[[dict], object]
    error: type
    words: tuple
    line: int | None = None
    extra: dict = field(default_factory=dict)

    def __repr__(self):
        return self.id


def _hm():
    return loaders.read(DATA / "hm.dump")


CALLS = [
    Call("radius-option", lambda t: {"f": copy(t, "hm.dump")}, lambda f: loaders.read(f["f"], radius=5e-4), InputError,
         ("hm.dump", "radius=0.0005", "'radius' column"), line=9),
    Call("radius-option-not-a-number", lambda t: {"f": copy(t, "hm.dump")}, lambda f: loaders.read(f["f"], radius="big"),
         InputError, ("radius='big'", "expected a number")),
    Call("local-pair-twice", lambda t: {"f": put(t, "d.local", local_with(local_rows() + [local_rows()[0]]))},
         lambda f: loaders.read_forces(f["f"], _hm()), FileFormatError, ("d.local", "listed twice", "lines 10 and 491"),
         line=491),
    Call("local-half", lambda t: {"f": put(t, "h.local", local_with(local_rows()[::2]))},
         lambda f: loaders.read_forces(f["f"], _hm()), FileFormatError, ("h.local", "241 of the 481")),
    Call("yade-pair-twice", lambda t: {"f": put(t, "y.txt", yade_interactions_with(lambda r: r[:4] + [r[2]] + r[4:]))},
         lambda f: loaders.read_forces(f["f"], loaders.read(DATA / "yade_spheres.txt")), FileFormatError,
         ("y.txt", "listed twice", "lines 7 and 9"), line=9),
    Call("dump-cut", cut_bytes("hm.dump", 5), lambda f: loaders.read(f["f"]), FileFormatError,
         ("hm.dump", "end-of-line"), line=225),
    Call("multi-frame-dump-cut-last-frame", lambda t: {"f": put_bytes(
        t, "mf.dump", (DATA / "hm_compress.dump").read_bytes()[:-9])},
         lambda f: loaders.read(f["f"]), FileFormatError, ("mf.dump", "end-of-line")),
    Call("frame-and-timestep", lambda t: {"f": copy(t, "hm_compress.dump")},
         lambda f: loaders.read(f["f"], frame=1, timestep=55000), InputError, ("not both",)),
    Call("local-units-contradict-option", lambda t: {"f": put(t, "u.local", sample("hm.local")[:2] + ["ITEM: UNITS", "cgs"]
                                                               + sample("hm.local")[2:])},
         lambda f: loaders.read_forces(f["f"], _hm(), units="si"), FileFormatError, ("u.local", "says units 'cgs'", "units='si'"),
         line=4),
    Call("dump-units-contradict-option", lambda t: {"f": put(t, "u.dump", sample("hm.dump")[:2] + ["ITEM: UNITS", "si"]
                                                              + sample("hm.dump")[2:])},
         lambda f: loaders.read(f["f"], units="cgs"), FileFormatError, ("u.dump", "says units 'si'", "units='cgs'"), line=4),
    Call("data-units-contradict-option", lambda t: {"f": put(t, "u.data", [sample("hm.data")[0] + ", units = cgs"]
                                                              + sample("hm.data")[1:])},
         lambda f: loaders.read(f["f"], units="si"), FileFormatError, ("u.data", "says units 'cgs'"), line=1),
    Call("dump-type-zero", lambda t: {"f": put(t, "t0.dump", dump_rows(lambda r: r[:2] + [set_field(r[2], 1, "0")] + r[3:]))},
         lambda f: loaders.read(f["f"]), FileFormatError, ("t0.dump", "column type: 0 must be 1 or more"), line=12),
    Call("dump-mass-negative",
         lambda t: {"f": put(t, "m.dump", dump_rows(lambda r: r[:2] + [set_field(r[2], 3, "-1e-6")] + r[3:]))},
         lambda f: loaders.read(f["f"]), FileFormatError, ("m.dump", "column mass: -1e-06 must be positive"), line=12),
    Call("dump-nan-token", lambda t: {"f": put(t, "n.dump", dump_rows(lambda r: [set_field(r[0], 4, "NaN")] + r[1:]))},
         lambda f: loaders.read(f["f"]), FileFormatError, ("n.dump", "column x: non-finite value 'NaN'"), line=10),
    Call("yade-two-materials", lambda t: {"f": put(t, "m.txt", (lambda ln: ln[:9] + [ln[9][:-1] + "1"] + ln[10:])(
        sample("yade_spheres.txt")))},
         lambda f: loaders.read(f["f"]), FileFormatError, ("m.txt", "matid 1 differs", "one material"), line=10),
    Call("yade-interactions-other-layout", lambda t: {"f": put(t, "l.txt", [
        "#format yade_interactions id1_id2_fn_nx_ny_nz_fsx_fsy_fsz"] + sample("yade_interactions.txt")[1:])},
         lambda f: loaders.read_forces(f["f"], loaders.read(DATA / "yade_spheres.txt")), FileFormatError,
         ("l.txt", "layout", "not supported"), line=1),
    Call("plain-degenerate-box-option", lambda t: {"f": fixed_width_plain(t, "p.txt")},
         lambda f: loaders.read(f["f"], box=[1e-2, 0, 0, 1e-2, 0, 0, 0, 0, 1e-2]), InputError, ("non-degenerate",)),
]


@pytest.mark.parametrize("case", CALLS, ids=[c.id for c in CALLS])
def test_loader_call(case, tmp_path):
    files = case.make(tmp_path)
    before = _hashes(files.values())
    with pytest.raises(case.error) as info:
        case.call(files)
    msg = str(info.value)
    if case.error is FileFormatError:
        assert msg.startswith(str(next(iter(files.values())))), msg
    if case.line is not None:
        assert re.search(rf"\bline {case.line}\b", msg), msg
    for w in case.words:
        assert w.lower() in msg.lower(), (w, msg)
    assert _hashes(files.values()) == before


# ----------------------------------------------------------------------------- read exactly
def test_earlier_frames_of_a_cut_dump_are_read():
    """A dump still being written (last frame cut) keeps its whole frames readable."""
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        f = put_bytes(Path(d), "mf.dump", (DATA / "hm_compress.dump").read_bytes()[:-9])
        p = loaders.read(f, frame=0)
    ref = loaders.read(DATA / "hm_compress.dump", frame=0)
    np.testing.assert_array_equal(p.positions, ref.positions)


def test_radius_option_still_fills_a_dump_without_radii(tmp_path):
    ln = sample("hm.dump")
    f = put(tmp_path, "nor.dump", ln[:8] + ["ITEM: ATOMS id type x y z"] + [" ".join(r.split()[:2] + r.split()[4:7])
                                                                          for r in ln[9:]])
    p = loaders.read(f, radius=5e-4)
    assert p.n == 216 and np.all(p.radii == 5e-4)


def test_consistent_radius_and_diameter_columns_are_read(tmp_path):
    ln = sample("hm.dump")
    f = put(tmp_path, "rd.dump", ln[:8] + [ln[8] + " diameter"] + [r + " " + repr(2 * float(r.split()[2])) for r in ln[9:]])
    np.testing.assert_array_equal(loaders.read(f).radii, _hm().radii)


@pytest.mark.parametrize("name, fmt", [("hm.dump", "lammps_dump"), ("hm.data", "lammps_data"),
                                       ("yade_spheres.txt", "yade"), ("plain", "plain"), ("xyz", "xyz")])
@pytest.mark.parametrize("encoding", ["utf-8-sig", "utf-16"])
def test_byte_order_mark_is_accepted(tmp_path, name, fmt, encoding):
    """A byte-order mark (Windows editors: UTF-8; PowerShell '>': UTF-16) is dropped, and
    the '# box' line it used to hide is found: the same packing as without it."""
    if name in ("plain", "xyz"):
        src = tmp_path / f"ref.{'txt' if name == 'plain' else 'xyz'}"
        loaders.write(src, _hm())
    else:
        src = DATA / name
    f = put_bytes(tmp_path, f"bom_{src.name}", src.read_text().encode(encoding))
    assert f.read_bytes()[:2] in (BOM[:2], b"\xff\xfe", b"\xfe\xff")
    assert loaders.detect(f) == fmt
    ref, p = loaders.read(src), loaders.read(f)
    np.testing.assert_array_equal(p.positions, ref.positions)
    np.testing.assert_array_equal(p.box.matrix, ref.box.matrix)


def test_byte_order_mark_cli_info_and_force_file(tmp_path, capsys):
    src = tmp_path / "ref.txt"
    loaders.write(src, _hm())
    f = put_bytes(tmp_path, "bom.txt", BOM + src.read_bytes())
    assert main(["info", str(f), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["n_particles"] == 216
    loc = put_bytes(tmp_path, "bom.local", BOM + (DATA / "hm.local").read_bytes())
    assert len(loaders.read_forces(loc, _hm())) == 481


def test_byte_order_mark_reference_table(tmp_path):
    f = put_bytes(tmp_path, "t.json", BOM + REFERENCE_PATH.read_bytes())
    assert len(ReferenceTable.load(f)) == len(ReferenceTable.load())


def test_files_without_final_newline_of_variable_width_are_read(tmp_path):
    """Hand-made files need not end with an end-of-line: the last line is checked against the
    widths of its column, and variable-width numbers (as the loaders write them) pass."""
    for fmt, sfx in (("plain", "txt"), ("xyz", "xyz"), ("lammps_data", "data")):
        src = tmp_path / f"ref.{sfx}"
        loaders.write(src, _hm(), format=fmt)
        text = src.read_text()
        if fmt == "lammps_data":  # a hand-made data file (no "LAMMPS data file" title)
            text = "my packing" + text[text.index("\n"):]
        f = put(tmp_path, f"nonl.{sfx}", [text.rstrip("\n")], newline=False)
        np.testing.assert_array_equal(loaders.read(f, format=fmt).positions, loaders.read(src, format=fmt).positions)
    whole = fixed_width_plain(tmp_path, "fw.txt", newline=False)  # fixed width, whole: read
    assert loaders.read(whole).n == 216


def test_partial_force_file_warning_from_the_loader(tmp_path):
    f = put(tmp_path, "m.local", local_with(local_rows()[:-3]))
    with pytest.warns(loaders.LoaderWarning, match=r"478 of the 481 contacts .*3 missing"):
        cf = loaders.read_forces(f, _hm())
    assert len(cf) == 478


# ----------------------------------------------------------------------------- every cut
@settings(max_examples=40, deadline=None)
@given(cut=st.floats(0.0, 1.0, exclude_max=True), which=st.sampled_from(["hm.dump", "hm.local", "hm.data", "tri.dump"]))
def test_every_truncation_of_a_lammps_file_is_refused(cut, which):
    """A LAMMPS file cut anywhere (at a line end, or in the middle of a number) is a
    FileFormatError naming it, never a packing with a cut value."""
    import tempfile
    data = (DATA / which).read_bytes()
    k = int(cut * (len(data) - 1))
    with tempfile.TemporaryDirectory() as d:
        f = put_bytes(Path(d), which, data[:k])
        with warnings.catch_warnings(), pytest.raises(FileFormatError) as info:
            warnings.simplefilter("ignore", loaders.LoaderWarning)
            if which == "hm.local":
                loaders.read_forces(f, _HM)
            else:
                loaders.read(f)
        assert str(info.value).startswith(str(f))


_HM = loaders.read(DATA / "hm.dump")


@pytest.mark.parametrize("gz", [False, True])
def test_text_larger_than_memory_is_refused_before_reading(tmp_path, monkeypatch, capsys, gz):
    """A file whose text would not fit in memory (or a gzip bomb) is a ResourceError naming
    it, before it is read, not an OOM kill; the CLI says so in one line (exit status 2)."""
    import gzip

    import quasistatic.resources as res
    from quasistatic.errors import ResourceError
    data = (DATA / "hm.dump").read_bytes()
    f = put_bytes(tmp_path, "big.dump" + (".gz" if gz else ""), gzip.compress(data) if gz else data)
    monkeypatch.setattr(res, "available_memory", lambda: 3 * len(data))
    with pytest.raises(ResourceError, match=r"big\.dump.* MiB of text"):
        loaders.read(f, format="lammps_dump")
    assert main(["info", str(f), "--format", "dump"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "more than the" in err
