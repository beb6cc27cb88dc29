"""The hostile-input harness every command joins: for each subcommand registered in
quasistatic.cli, a missing, an empty, a random-binary and a truncated file given where it
takes a FILE give exit status 2 with a one-line message and no traceback; every output
that names the command's input (or an existing file it must not replace) is refused and
leaves that file byte-identical.

A new command, or a new FILE/output option of a command, must be added to INVOCATIONS:
test_every_command_and_file_option_is_in_the_table fails until it is.  Nothing here runs
MD for real: the MD commands are pointed at bad inputs, which they refuse before starting.
"""

from __future__ import annotations

import argparse
import random
import shutil
from pathlib import Path

import pytest

from quasistatic.cli import COMMANDS, build_parser, main

DATA = Path(__file__).parent / "data"
LATTICE = ["lattice", "fcc", "--cells", "2", "--diameter", "1e-3", "--overlap", "1e-5"]
MD = ["--quiet"]
TRIAXIAL = ["--pressure", "1e5", "--to", "0.01", "--inertia-number", "1e-3", *MD]

def reader(argv: list) -> list:
    """The file options that every command reading a packing takes (cli._common.add_reader_options),
    on the LAMMPS dump of ``argv``: a hostile contact-force file, a hostile file as --box."""
    return [([*argv, "--forces", "{file}"], ".local"), ([*argv, "--box", "{file}"], ".data")]


#: How each command takes files and what it writes.
#:   files:  (argv, suffix[, kinds]) with {file} where a hostile file goes (kinds: which of
#:           HOSTILE; default all); {good} is a valid packing (the 32-grain fcc lattice),
#:           {dump} a LAMMPS dump, {out} a fresh output, {dir} a hostile folder.
#:   writes: (argv, input name[, words]): {input} is an existing file of that name (a
#:           quasistatic file, or text for a .txt) named as an output; the command must
#:           refuse (the message holding ``words``, default "input file") and leave it as it was;
#:           {indir} is the folder holding it.
INVOCATIONS = {
    "demo": {"files": [],
             "writes": [(["demo", "-o", "{input}", "--quiet"], "in.h5", "not a folder")]},
    "lattice": {"files": [],
                "writes": [([*LATTICE, "-o", "{input}"], "notes.txt", "refusing to overwrite")]},
    "prepare": {"files": [(["prepare", "--n", "20", *MD, "--checkpoint", "{file}", "-o", "{out}"], ".ckpt",
                           ("empty", "binary", "truncated")),  # a missing checkpoint: a fresh run
                          # the LAMMPS executable: a missing or non-executable file is a missing dependency
                          (["prepare", "--engine", "lammps", "--n", "20", *MD, "--lmp", "{file}", "-o", "{out}"], "")],
                "writes": [(["prepare", "--n", "20", *MD, "-o", "{input}"], "notes.txt", "refusing to overwrite"),
                           (["prepare", "--engine", "lammps", "--n", "20", *MD, "-o", "{input}"], "notes.txt",
                            "refusing to overwrite"),
                           (["prepare", "--n", "20", *MD, "--checkpoint", "{input}", "-o", "{out}"], "notes.txt",
                            "refusing to overwrite")]},
    "compress": {"files": [(["compress", "{file}", "--pressures", "1e6", *MD, "-o", "{out}"], ".h5"),
                           *reader(["compress", "{dump}", "--pressures", "1e6", *MD, "-o", "{out}"]),
                           (["compress", "{good}", "--pressures", "1e6", *MD, "--checkpoint", "{file}", "-o", "{out}"],
                            ".ckpt", ("empty", "binary", "truncated")),
                           (["compress", "{file}", "--engine", "lammps", "--ranks", "2", "--pressures", "1e6", *MD,
                             "-o", "{out}"], ".h5"),
                           (["compress", "{good}", "--engine", "lammps", "--pressures", "1e6", *MD, "--lmp", "{file}",
                             "-o", "{out}"], "")],
                 "writes": [(["compress", "{input}", "--pressures", "1e6", *MD, "-o", "{input}"], "in.h5"),
                            (["compress", "{input}", "--engine", "lammps", "--pressures", "1e6", *MD, "-o", "{input}"],
                             "in.h5"),
                            (["compress", "{input}", "--pressures", "1e6", *MD, "--checkpoint", "{input}",
                              "-o", "{out}"], "in.h5")]},
    "triaxial": {"files": [(["triaxial", "{file}", *TRIAXIAL, "-o", "{out}"], ".h5"),
                           *reader(["triaxial", "{dump}", *TRIAXIAL, "-o", "{out}"]),
                           (["triaxial", "{good}", *TRIAXIAL, "--checkpoint", "{file}", "-o", "{out}"], ".ckpt",
                            ("empty", "binary", "truncated"))],
                 "writes": [(["triaxial", "{input}", *TRIAXIAL, "-o", "{input}"], "in.h5"),
                            (["triaxial", "{input}", *TRIAXIAL, "--checkpoint", "{input}", "-o", "{out}"], "in.h5"),
                            (["triaxial", "{input}", *TRIAXIAL, "--plot", "{input}", "-o", "{out}"], "in.png")]},
    "triaxial-report": {"files": [(["triaxial-report", "{file}"], ".h5"),
                                  (["triaxial-report", "a={file}", "b={good}"], ".h5")],
                        "writes": [(["triaxial-report", "{input}", "--plot", "{input}"], "in.png"),
                                   (["triaxial-report", "{input}", "--dilatancy-plot", "{input}"], "in.png")]},
    "check-tangent": {"files": [(["check-tangent", "{file}", *MD], ".h5"), *reader(["check-tangent", "{dump}", *MD])],
                      "writes": [(["check-tangent", "{input}", *MD, "-o", "{input}"], "in.h5"),
                                 (["check-tangent", "{input}", *MD, "--plot", "{input}"], "in.png")]},
    "moduli": {"files": [(["moduli", "{file}"], ".h5"), *reader(["moduli", "{dump}"])], "writes": []},
    "stability": {"files": [(["stability", "{file}"], ".h5"), *reader(["stability", "{dump}"])],
                  "writes": [(["stability", "{input}", "--save-modes", "{input}"], "in.npz"),
                             (["stability", str(DATA / "hm.dump"), "--forces", "{input}", "--save-modes", "{input}"],
                              "in.npz")]},
    "network": {"files": [(["network", "{file}"], ".h5"), *reader(["network", "{dump}"])],
                "writes": [(["network", "{input}", "--graphml", "{input}"], "in.h5"),
                           (["network", "{input}", "--plot", "{input}"], "in.png"),
                           (["network", "{input}", "--slice", "{input}"], "in.png")]},
    "texture": {"files": [(["texture", "{file}"], ".h5"), *reader(["texture", "{dump}"])],
                "writes": [(["texture", "{input}", "--plot", "{input}"], "in.png"),
                           (["texture", str(DATA / "hm.dump"), "--box", "{input}", "--plot", "{input}"], "in.png")]},
    "classify": {"files": [(["classify", "{file}"], ".h5"), (["classify", "{good}", "--table", "{file}"], ".json"),
                           *reader(["classify", "{dump}"])],
                 "writes": []},
    "study": {"files": [],
              "writes": [(["study", "--n", "20", *MD, "-o", "{input}"], "in.h5", "not a folder"),
                         (["study", "--n", "20", *MD, "--workers", "2", "-o", "{input}"], "in.h5", "not a folder"),
                         (["study", "--n", "20", *MD, "--scheduler", "tcp://127.0.0.1:9", "-o", "{input}"], "in.h5",
                          "not a folder")]},
    # --workers: the bad files are read by a worker process, and its error comes back as one line
    "report": {"files": [(["report", "{dir}", "--quiet"], ""), (["report", "{dir}", "--quiet", "--workers", "1"], "")],
               "writes": [(["report", "{indir}", "--quiet", "-o", "{input}"], "in.h5"),
                          (["report", "{indir}", "--quiet", "--workers", "1", "-o", "{input}"], "in.h5")]},
    "convert": {"files": [(["convert", "{file}", "-o", "{out}"], ".h5"),
                          (["convert", "{file}", "-o", "{out}"], ".dump"),
                          (["convert", "{file}", "--to", "vtu", "-o", "{out}"], ".xyz"),
                          *reader(["convert", "{dump}", "-o", "{out}"])],
                "writes": [(["convert", "{input}", "-o", "{input}"], "in.h5"),
                           (["convert", "{input}", "-o", "{input}"], "in.dump"),
                           (["convert", "{input}", "-o", "{input}"], "in.vtu"),
                           (["convert", "{input}", "-o", "{input}"], "in.xyz"),
                           (["convert", "{input}", "--to", "contacts", "-o", "{input}"], "in.h5"),
                           (["convert", str(DATA / "hm.dump"), "--forces", "{input}", "-o", "{input}"], "in.local"),
                           (["convert", "{input}", "--index", "0", "-o", "{input}"], "multi.dump")]},
    "info": {"files": [(["info", "{file}"], ".h5"), (["info", "{file}"], ".xyz"), *reader(["info", "{dump}"])],
             "writes": []},
    "tile": {"files": [(["tile", "{file}", "--times", "2", "-o", "{out}"], ".h5"),
                       *reader(["tile", "{dump}", "--times", "2", "-o", "{out}"])],
             "writes": [(["tile", "{input}", "--times", "2", "-o", "{input}"], "in.h5"),
                        (["tile", str(DATA / "hm.dump"), "--times", "2", "-o", "{input}"], "notes.txt",
                         "refusing to overwrite")]},
}

HOSTILE = ("missing", "empty", "binary", "truncated")
#: Cases that fail today, by test id, with the reason (strict: they must be removed once fixed).
KNOWN_BUGS: dict = {}
#: Parameters that name files (by dest), and metavars that say so: the table must cover them.
_PATH_DESTS = {"file", "files", "input", "folder", "output", "out", "checkpoint", "forces", "table", "box", "plot",
               "slice", "graphml", "save_modes", "dilatancy_plot"}
_PATH_METAVARS = ("FILE", "OUT", "DIR", "JSON", ".")


def _subparsers() -> dict:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _path_parameters(sp) -> list[str]:
    """The option strings (or positional dests) of ``sp`` that name files."""
    out = []
    for a in sp._actions:
        meta = str(a.metavar or "")
        if a.dest in _PATH_DESTS or any(m in meta for m in _PATH_METAVARS):
            out.append(a.option_strings[-1] if a.option_strings else a.dest)
    return out


def test_every_command_and_file_option_is_in_the_table():
    parsers = _subparsers()
    assert len(parsers) == len(COMMANDS)
    missing = sorted(set(parsers) - set(INVOCATIONS))
    assert not missing, (
        f"command(s) {', '.join(missing)} are not in tests/test_hostile_cli.py INVOCATIONS: add how each takes "
        "files (hostile inputs must give exit 2 and one line) and what it writes (its input named as output "
        "must be refused)")
    assert not set(INVOCATIONS) - set(parsers), "INVOCATIONS names commands that no longer exist"
    for name, sp in parsers.items():
        spec = INVOCATIONS[name]
        used = {a for argv, *_ in spec["files"] + spec["writes"] for a in argv}
        for param in _path_parameters(sp):
            if param.startswith("-"):
                assert param in used or any(o in used for a in sp._actions if param in a.option_strings
                                            for o in a.option_strings), (
                    f"{name} {param}: names a file but no invocation of INVOCATIONS[{name!r}] uses it; add one")
            else:
                assert spec["files"], f"{name} takes {param.upper()} but INVOCATIONS[{name!r}]['files'] is empty"


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """The valid inputs: an fcc lattice packing, its first half (truncated), random bytes."""
    root = tmp_path_factory.mktemp("hostile")
    good = root / "good.h5"
    assert main([*LATTICE, "-o", str(good)]) == 0
    return {"root": root, "good": good, "binary": random.Random(0).randbytes(4096),
            "truncated": good.read_bytes()[: good.stat().st_size // 2]}


def _hostile(tmp_path: Path, files: dict, kind: str, suffix: str) -> Path:
    f = tmp_path / f"hostile{suffix}"
    if kind != "missing":
        f.write_bytes({"empty": b"", "binary": files["binary"], "truncated": files["truncated"]}[kind])
    return f


def _hostile_dir(tmp_path: Path, files: dict, kind: str) -> Path:
    d = tmp_path / "folder"
    if kind == "empty":
        d.write_bytes(b"")  # a file where a folder is expected
    elif kind != "missing":
        d.mkdir()
        (d / "x.h5").write_bytes(files[kind])
    return d


def _check_error(capsys, command: str) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.startswith(f"quasistatic {command}: error:")]
    assert len(lines) == 1 and err.rstrip().endswith(lines[0]), f"not one error line at the end of:\n{err}"
    return lines[0]


_FILE_CASES = [(name, k, argv, suffix, kind)
               for name, spec in INVOCATIONS.items()
               for k, (argv, suffix, *kinds) in enumerate(spec["files"])
               for kind in (kinds[0] if kinds else HOSTILE)]


def _case(values: tuple, case_id: str):
    bug = KNOWN_BUGS.get(case_id)
    return pytest.param(*values, id=case_id, marks=[pytest.mark.xfail(reason=bug, strict=True)] if bug else [])


@pytest.mark.parametrize("name, k, argv, suffix, kind",
                         [_case(c, f"{c[0]}-{c[1]}-{c[4]}{c[3]}") for c in _FILE_CASES])
def test_hostile_file_gives_exit_2_and_one_line(files, tmp_path, capsys, name, k, argv, suffix, kind):
    fill = {"good": files["good"], "dump": DATA / "hm.dump", "out": tmp_path / "out.h5"}
    if "{dir}" in argv:
        fill["dir"] = _hostile_dir(tmp_path, files, kind)
    else:
        fill["file"] = _hostile(tmp_path, files, kind, suffix)
    before = fill.get("file", fill.get("dir"))
    snapshot = before.read_bytes() if before.is_file() else None
    assert main([a.format(**fill) for a in argv]) == 2
    msg = _check_error(capsys, name)
    assert len(msg) < 2000
    if snapshot is not None:
        assert before.read_bytes() == snapshot
    assert not (tmp_path / "out.h5").exists()


_WRITE_CASES = [(name, k, argv, input_name, *(words or ["input file"]))
                for name, spec in INVOCATIONS.items()
                for k, (argv, input_name, *words) in enumerate(spec["writes"])]


@pytest.mark.parametrize("name, k, argv, input_name, words",
                         [_case(c, f"{c[0]}-{c[1]}-{c[3]}") for c in _WRITE_CASES])
def test_output_naming_the_input_is_refused(files, tmp_path, capsys, name, k, argv, input_name, words):
    indir = tmp_path / "in"
    indir.mkdir()
    target = indir / input_name
    if input_name.endswith(".txt"):
        target.write_text("notes that must survive\n")
    elif input_name == "multi.dump":
        shutil.copy(DATA / "hm_compress.dump", target)  # four frames
    elif input_name.endswith(".dump"):
        shutil.copy(DATA / "hm.dump", target)
    else:
        shutil.copy(files["good"], target)  # a quasistatic file, whatever its suffix
    before = target.read_bytes()
    out = tmp_path / "out.h5"
    assert main([a.format(input=target, indir=indir, out=out) for a in argv]) == 2
    assert words in _check_error(capsys, name)
    assert target.read_bytes() == before
    assert sorted(p.name for p in indir.iterdir()) == [input_name]  # no temporary, lock or side file left
    assert not out.exists()
