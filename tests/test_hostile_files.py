"""Hostile files and faults: no code from a data file, never destroy an input, one run per
output, stale temporaries cleaned, typed errors for corrupt HDF5 attributes, a full disk, a
file-size limit and a file locked by another process (docs/reliability.md, "Files")."""

from __future__ import annotations

import ast
import errno
import fcntl
import json
import os
import pickle
import re
import shutil
import subprocess
import sys
import time
import warnings
import zipfile
from pathlib import Path

import h5py
import numpy as np
import pytest

import quasistatic as q
from quasistatic import io
from quasistatic.cli import main
from quasistatic.errors import FileFormatError, OutputError
from quasistatic.lattices import lattice
from quasistatic.md.checkpoint import FORMAT_VERSION, load_checkpoint, save_checkpoint

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).parent / "data"
LATTICE = ["lattice", "fcc", "--cells", "2", "--diameter", "1e-3", "--overlap", "1e-5"]


@pytest.fixture
def fcc(tmp_path, capsys):
    """A 32-grain fcc packing written by the CLI."""
    f = tmp_path / "fcc.h5"
    assert main([*LATTICE, "-o", str(f)]) == 0
    capsys.readouterr()
    return f


def _error(capsys, command: str) -> str:
    """The CLI's one-line error message (the last line of stderr), checked to be the only
    error line and free of tracebacks."""
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.startswith(f"quasistatic {command}: error:")]
    assert len(lines) == 1 and err.rstrip().endswith(lines[0]), err
    return lines[0]


# ============================================================== 1. no code from a data file
class _Planted:
    """Unpickling this runs ``open(marker, "w")``: the marker file appears if anything unpickles it."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _plant(path: Path, marker: Path, protocol: int = pickle.HIGHEST_PROTOCOL) -> bytes:
    data = pickle.dumps({"magic": "quasistatic-md-checkpoint-1", "state": _Planted(marker)}, protocol=protocol)
    path.write_bytes(data)
    return data


def test_malicious_checkpoint_is_never_unpickled_by_prepare(tmp_path, capsys):
    """The issue's example: OUTPUT.ckpt is resumed automatically; a crafted pickle there must
    not run.  Exit 2, a message saying why, the planted file left as it was."""
    out, marker = tmp_path / "out.h5", tmp_path / "marker"
    ckpt = tmp_path / "out.h5.ckpt"  # where prepare looks (cli/_md.checkpoint_path)
    data = _plant(ckpt, marker)
    assert main(["prepare", "--n", "20", "--quiet", "-o", str(out)]) == 2
    assert not marker.exists()
    msg = _error(capsys, "prepare")
    assert str(ckpt) in msg and "pickle" in msg and "refused without being read" in msg
    assert ckpt.read_bytes() == data and not out.exists()


@pytest.mark.parametrize("protocol", range(pickle.HIGHEST_PROTOCOL + 1))
def test_no_pickle_protocol_is_unpickled(tmp_path, protocol):
    marker = tmp_path / "marker"
    _plant(tmp_path / "c.ckpt", marker, protocol)
    with pytest.raises(FileFormatError, match="c.ckpt"):
        load_checkpoint(tmp_path / "c.ckpt")
    assert not marker.exists()


def test_object_arrays_inside_a_checkpoint_are_refused_unread(tmp_path):
    """A zip that looks like a checkpoint but holds a pickled (object) array."""
    marker = tmp_path / "marker"
    ok = tmp_path / "ok.ckpt"
    save_checkpoint(ok, {"x": np.arange(3.0)})
    bad = tmp_path / "bad.ckpt"
    with zipfile.ZipFile(ok) as src, zipfile.ZipFile(bad, "w") as dst:
        dst.writestr("header.json", src.read("header.json"))
        with dst.open("a0.npy", "w") as f:
            np.lib.format.write_array(f, np.array([_Planted(marker)], dtype=object), allow_pickle=True)
    with pytest.raises(FileFormatError, match="dtype object"):
        load_checkpoint(bad)
    assert not marker.exists()


def test_checkpoint_round_trip_keeps_every_type(tmp_path):
    """Everything the MD runs store (docs in md/checkpoint.py), values and types exactly:
    a resumed run must continue bit for bit."""
    pk = lattice("fcc", 2, 1e-3, 1e-5)
    c = q.find_contacts(pk)
    pk = pk.with_forces(q.ContactForces(c.i, c.j, c.image, c.normal_force, np.zeros((len(c), 3))))
    log = [0.5, np.float64(0.25), float("nan"), *np.linspace(0, 1, 20)]
    state = {"meta": {"n": 20, "pressure": 1e4, "path": (1e4, 2e5), "flag": True, "none": None, "s": "é",
                      "inf": float("-inf")},
             "engine": {"s": np.random.default_rng(0).random((5, 3)), "order": np.arange(5), "F": np.zeros((0, 3)),
                        "fortran": np.asfortranarray(np.ones((3, 2))), "step": np.int64(7), "dt": np.float64(1e-7),
                        "sort": np.bool_(True), "c": np.complex128(1 + 2j) * np.ones(2)},
             "log": {"p": log, "step": list(range(30)), "short": [1, np.int64(2)], "mixed": [1, "a", None]},
             "results": {"packing_0": pk, "law": pk.material.law, "box": pk.box, "nested": [[1.0, 2.0], []]}}
    f = tmp_path / "s.ckpt"
    save_checkpoint(f, state)
    back = load_checkpoint(f)

    def same(a, b, where="state"):
        assert type(a) is type(b), where
        if isinstance(a, dict):
            assert list(a) == list(b), where
            for k in a:
                same(a[k], b[k], f"{where}/{k}")
        elif isinstance(a, (list, tuple)):
            assert len(a) == len(b), where
            for k, (x, y) in enumerate(zip(a, b)):
                same(x, y, f"{where}[{k}]")
        elif isinstance(a, np.ndarray):
            assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes("A") == b.tobytes("A"), where
            assert a.flags.f_contiguous == b.flags.f_contiguous, where
        elif hasattr(a, "__dataclass_fields__"):
            for name in a.__dataclass_fields__:
                same(getattr(a, name), getattr(b, name), f"{where}.{name}")
        elif isinstance(a, float) and a != a:
            assert b != b, where
        else:
            assert a == b, where

    same(state, back)
    # readable by numpy itself, without pickle
    with np.load(f, allow_pickle=False) as z:
        assert np.array_equal(z["a0"], state["engine"]["s"])
    with pytest.raises(TypeError, match="not storable"):
        save_checkpoint(tmp_path / "x.ckpt", {"f": lambda: 0})


def _rewrite(src: Path, dst: Path, edit) -> None:
    """Copy the checkpoint ``src`` to ``dst`` with its header passed through ``edit``."""
    with zipfile.ZipFile(src) as a, zipfile.ZipFile(dst, "w") as b:
        for info in a.infolist():
            data = a.read(info)
            if info.filename == "header.json":
                data = json.dumps(edit(json.loads(data))).encode()
            b.writestr(info.filename, data)


@pytest.mark.parametrize("edit, words", [
    (lambda h: {**h, "format_version": FORMAT_VERSION + 1}, "newer"),
    (lambda h: {**h, "format_version": 1.5}, "invalid format_version"),
    (lambda h: {**h, "magic": "something else"}, "no magic"),
    (lambda h: {**h, "state": {"$object": "os.system", "fields": {"$dict": {}}}}, "unexpected node"),
    (lambda h: {**h, "state": {"$dict": {"x": {"$array": "a99"}}}}, "a99"),
    (lambda h: {**h, "state": {"$dict": {"x": {"$scalar": "O", "value": 1}}}}, "bad numpy scalar"),
    (lambda h: {**h, "state": {"$dict": {"p": {"$object": "Box", "fields": {"$dict": {"matrix": 1}}}}}},
     "invalid Box"),
])
def test_bad_checkpoint_headers(tmp_path, edit, words):
    ok = tmp_path / "ok.ckpt"
    save_checkpoint(ok, {"x": np.arange(3.0)})
    bad = tmp_path / "bad.ckpt"
    _rewrite(ok, bad, edit)
    with pytest.raises(FileFormatError, match=words) as info:
        load_checkpoint(bad)
    assert "bad.ckpt" in str(info.value)


def test_corrupt_checkpoints(tmp_path):
    ok = tmp_path / "ok.ckpt"
    save_checkpoint(ok, {"x": np.arange(1000.0)})
    data = ok.read_bytes()
    cases = {"empty.ckpt": b"", "text.ckpt": b"hello\n", "trunc.ckpt": data[: len(data) // 2],
             "flip.ckpt": data[:200] + bytes([data[200] ^ 0xFF]) + data[201:]}
    for name, content in cases.items():
        (tmp_path / name).write_bytes(content)
        with pytest.raises(FileFormatError, match=name):
            load_checkpoint(tmp_path / name)
    # an array header claiming far more data than stored: refused before any allocation
    big = tmp_path / "big.ckpt"
    with zipfile.ZipFile(ok) as a, zipfile.ZipFile(big, "w") as b:
        b.writestr("header.json", a.read("header.json"))
        with b.open("a0.npy", "w") as f:
            np.lib.format.write_array_header_1_0(f, {"descr": "<f8", "fortran_order": False, "shape": (10**12,)})
            f.write(b"\0" * 64)
    with pytest.raises(FileFormatError, match="does not match its stored size"):
        load_checkpoint(big)
    # compressed members (a zip bomb) are refused
    packed = tmp_path / "packed.ckpt"
    with zipfile.ZipFile(ok) as a, zipfile.ZipFile(packed, "w", compression=zipfile.ZIP_DEFLATED) as b:
        for info in a.infolist():
            b.writestr(info.filename, a.read(info))
    with pytest.raises(FileFormatError, match="compressed"):
        load_checkpoint(packed)


_DANGEROUS_CALLS = {"eval", "exec"}
_DANGEROUS_MODULES = {"pickle", "cPickle", "dill", "cloudpickle", "marshal", "shelve", "yaml", "joblib", "jsonpickle"}
_SUSPECT = re.compile(r"\b(?:" + "|".join(_DANGEROUS_CALLS) + "|" + "|".join(_DANGEROUS_MODULES) + r")\b|\bload\(")


def test_no_read_path_can_run_code_from_a_file():
    """Audit of quasistatic/, loaders/ and benchmarks/: no pickle-like module, no eval/exec,
    and every np.load passes allow_pickle=False.  A new one fails here."""
    found = []
    for folder in ("quasistatic", "loaders", "benchmarks"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            text = path.read_text(encoding="utf-8")
            if not _SUSPECT.search(text):  # parse only the files that mention a suspect name
                continue
            tree = ast.parse(text, str(path))
            rel = path.relative_to(ROOT)
            for node in ast.walk(tree):
                if not isinstance(node, (ast.Import, ast.ImportFrom, ast.Call)):
                    continue
                where = f"{rel}:{node.lineno}"
                if isinstance(node, (ast.Import, ast.ImportFrom)):
                    names = [a.name for a in node.names] + ([node.module] if isinstance(node, ast.ImportFrom) else [])
                    found += [f"{where}: imports {n}" for n in names if n and n.split(".")[0] in _DANGEROUS_MODULES]
                elif isinstance(node, ast.Call):
                    f = node.func
                    name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else ""
                    if isinstance(f, ast.Name) and name in _DANGEROUS_CALLS:
                        found.append(f"{where}: calls {name}()")
                    if name == "load" and isinstance(f, ast.Attribute) and getattr(f.value, "id", "") in ("np", "numpy"):
                        ok = any(k.arg == "allow_pickle" and isinstance(k.value, ast.Constant) and k.value.value is False
                                 for k in node.keywords)
                        if not ok:
                            found.append(f"{where}: np.load without allow_pickle=False")
    assert not found, "\n".join(found)


# ============================================================== 2. never destroy an input
def _snapshot(*paths):
    return {p: Path(p).read_bytes() for p in paths}


def test_output_through_a_symlink_or_hard_link_to_the_input(fcc, tmp_path, capsys):
    before = _snapshot(fcc)
    sym, hard = tmp_path / "sym.h5", tmp_path / "hard.h5"
    sym.symlink_to(fcc)
    os.link(fcc, hard)
    for out in (sym, hard):
        assert main(["network", str(fcc), "--graphml", str(out)]) == 2
        msg = _error(capsys, "network")
        assert "input file" in msg and "same file through a link" in msg
        assert main(["convert", str(out), "-o", str(fcc)]) == 2
        assert "input file" in _error(capsys, "convert")
    assert _snapshot(fcc) == before and sym.is_symlink()


def test_convert_refuses_to_overwrite_its_multi_frame_dump(tmp_path, capsys):
    """`convert multi.dump --index 0 -o multi.dump` would lose the other frames."""
    dump = tmp_path / "multi.dump"
    shutil.copy(DATA / "hm_compress.dump", dump)
    before = _snapshot(dump)
    assert main(["convert", str(dump), "--index", "0", "--radius", "5e-4", "-o", str(dump)]) == 2
    assert "would destroy the input" in _error(capsys, "convert")
    assert _snapshot(dump) == before


def test_forces_and_box_files_are_inputs_too(tmp_path, capsys):
    dump, local = tmp_path / "hm.dump", tmp_path / "hm.local"
    shutil.copy(DATA / "hm.dump", dump)
    shutil.copy(DATA / "hm.local", local)
    before = _snapshot(dump, local)
    assert main(["convert", str(dump), "--forces", str(local), "-o", str(local)]) == 2
    assert "input file" in _error(capsys, "convert")
    assert main(["convert", str(dump), "--box", str(local), "-o", str(local)]) == 2
    assert "input file" in _error(capsys, "convert")
    assert _snapshot(dump, local) == before


@pytest.mark.parametrize("argv, existing, words", [
    (["network", "{fcc}", "--graphml", "{x}"], "packing", "is a quasistatic HDF5 file, not a GraphML file"),
    ([*LATTICE, "-o", "{x}"], "text", "is a text file, not a quasistatic HDF5 file"),
    ([*LATTICE, "-o", "{x}"], "foreign-hdf5", "HDF5 file not written by quasistatic"),
    (["texture", "{fcc}", "--plot", "{x}"], "packing", "not a PNG picture"),
    (["stability", "{fcc}", "--save-modes", "{x}"], "packing", "not an npz archive"),
    (["convert", "{fcc}", "-o", "{x}"], "packing", "not a text file"),
    ([*LATTICE, "-o", "{x}"], "folder", "is a folder"),
    ([*LATTICE, "-o", "{x}"], "fifo", "not a regular file"),
    (["study", "--n", "20", "-o", "{x}"], "packing", "not a folder"),
])
def test_outputs_never_overwrite_a_file_of_another_kind(fcc, tmp_path, capsys, argv, existing, words):
    """An existing file of another kind than the output is left alone (exit 2), whatever its name."""
    suffix = {"--graphml": ".h5", "--plot": ".png", "--save-modes": ".npz"}.get(argv[-2], ".h5")
    if argv[0] == "convert":
        suffix = ".xyz"
    x = tmp_path / f"existing{suffix}"
    if existing == "packing":
        shutil.copy(fcc, x)
    elif existing == "text":
        x.write_text("my notes\n")
    elif existing == "foreign-hdf5":
        with h5py.File(x, "w") as f:
            f["data"] = np.arange(10)
    elif existing == "folder":
        x.mkdir()
    elif existing == "fifo":
        os.mkfifo(x)
    before = x.read_bytes() if x.is_file() else None
    argv = [a.format(fcc=fcc, x=x) for a in argv]
    assert main(argv) == 2
    assert words in _error(capsys, argv[0])
    if before is not None:
        assert x.read_bytes() == before


def test_an_output_of_the_same_kind_is_replaced(fcc, tmp_path, capsys):
    """The guard refuses what would destroy; it does not stop the usual rewrite of an output."""
    out = tmp_path / "again.h5"
    for _ in range(2):
        assert main([*LATTICE, "-o", str(out)]) == 0
    assert main(["network", str(fcc), "--graphml", str(tmp_path / "g.graphml")]) == 0
    assert main(["network", str(fcc), "--graphml", str(tmp_path / "g.graphml")]) == 0
    (tmp_path / "empty.h5").write_bytes(b"")  # an empty file holds nothing to lose
    assert main([*LATTICE, "-o", str(tmp_path / "empty.h5")]) == 0
    assert io.load(tmp_path / "empty.h5").n == 32


def test_two_outputs_of_one_command_must_differ(fcc, tmp_path, capsys):
    pic = tmp_path / "a.png"
    assert main(["network", str(fcc), "--plot", str(pic), "--slice", str(pic)]) == 2
    assert "also given as --plot" in _error(capsys, "network")


# ---------------------------------------------------------------- one run per output
_HOLDER = ("import sys, time; from pathlib import Path; from quasistatic import io\n"
           "with io.output_lock(Path(sys.argv[1])):\n    print('locked', flush=True); time.sleep(60)\n")


@pytest.mark.parametrize("command", ["prepare", "compress", "triaxial", "study"])
def test_second_run_on_the_same_output_fails_at_once(fcc, tmp_path, capsys, command):
    """The lock is held here (this process); the command, started on the same output, stops
    at once with exit 2 and names the process holding it, and writes nothing."""
    out = tmp_path / ("study" if command == "study" else "out.h5")
    argv = {"prepare": ["prepare", "--n", "20", "--quiet", "-o", str(out)],
            "compress": ["compress", str(fcc), "--pressures", "1e6", "--quiet", "-o", str(out)],
            "triaxial": ["triaxial", str(fcc), "--pressure", "1e5", "--to", "0.01", "--inertia-number", "1e-3",
                         "--quiet", "-o", str(out)],
            "study": ["study", "--n", "20", "--seeds", "1", "--states", "A", "--pressures", "1e4", "--quiet",
                      "-o", str(out)]}[command]
    with io.output_lock(out):
        t0 = time.perf_counter()
        assert main(argv) == 2
        assert time.perf_counter() - t0 < 10
    msg = _error(capsys, command)
    assert f"another run (process {os.getpid()})" in msg and str(out) in msg
    assert not out.exists() and not (tmp_path / "out.h5.ckpt").exists()
    assert not list(tmp_path.glob(".*.lock"))  # released


def test_the_checkpoint_is_locked_too(tmp_path, capsys):
    """Two runs with different outputs but one --checkpoint would overwrite each other's."""
    ckpt = tmp_path / "shared.ckpt"
    with io.output_lock(ckpt):
        assert main(["prepare", "--n", "20", "--quiet", "--checkpoint", str(ckpt), "-o", str(tmp_path / "b.h5")]) == 2
    assert "another run" in _error(capsys, "prepare")


def test_lock_held_by_another_process_names_it(tmp_path, capsys):
    out = tmp_path / "out.h5"
    holder = subprocess.Popen([sys.executable, "-c", _HOLDER, str(out)], stdout=subprocess.PIPE, text=True,
                              cwd=ROOT)
    try:
        assert holder.stdout.readline().strip() == "locked"
        assert main(["prepare", "--n", "20", "--quiet", "-o", str(out)]) == 2
        assert f"process {holder.pid}" in _error(capsys, "prepare")
    finally:
        holder.kill()
        holder.wait()
    # killed (as by kill -9): the system released the lock; the file left behind blocks nothing
    with io.output_lock(out) as _:
        pass


# ---------------------------------------------------------------- stale temporary files
def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_stale_temporaries_of_a_killed_writer_are_removed(tmp_path, capsys):
    """A writer killed by SIGKILL inside atomic_path leaves .NAME.<pid>-<host>.<random>.tmp;
    the next write of the same output removes it and says so (the CLI: one line)."""
    out = tmp_path / "p.h5"
    code = ("import os, sys; from quasistatic import io\n"
            "with io.atomic_path(sys.argv[1]) as tmp:\n"
            "    tmp.write_bytes(b'half' * 1000); os.kill(os.getpid(), 9)\n")
    r = subprocess.run([sys.executable, "-c", code, str(out)], cwd=ROOT)
    assert r.returncode == -9
    left = list(tmp_path.glob(".p.h5.*.tmp"))
    assert len(left) == 1 and not out.exists()
    assert main([*LATTICE, "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert err.startswith(f"quasistatic lattice: note: {out}: removed {left[0].name} (4000 bytes), a temporary "
                          "file left by an interrupted write (its writer, process ") and err.count("\n") == 1
    assert sorted(x.name for x in tmp_path.iterdir()) == ["p.h5"]


def test_temporaries_of_live_writers_are_kept(tmp_path):
    out = tmp_path / "p.h5"
    host = io._HOST
    dead = tmp_path / f".p.h5.{_dead_pid()}-{host}.abcdefgh.tmp"
    live = tmp_path / f".p.h5.{os.getpid()}-{host}.abcdefgh.tmp"  # this process: alive
    remote = tmp_path / f".p.h5.{_dead_pid()}-00000000.abcdefgh.tmp"  # another host: cannot tell
    old, fresh = tmp_path / ".p.h5.oldabcde.tmp", tmp_path / ".p.h5.freshabc.tmp"  # older versions: no pid
    other = tmp_path / f".q.h5.{_dead_pid()}-{host}.abcdefgh.tmp"  # another output
    for f in (dead, live, remote, old, fresh, other):
        f.write_bytes(b"x")
    os.utime(old, (time.time() - 2 * io.LEGACY_TEMP_AGE,) * 2)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        io.save(out, lattice("fcc", 2))
    said = " ".join(str(w.message) for w in caught)
    assert dead.name in said and old.name in said and len(caught) == 2
    assert not dead.exists() and not old.exists()
    assert live.exists() and remote.exists() and fresh.exists() and other.exists()


# ============================================================== 3. io errors
def _attr(f: Path, name: str, value, group: str = "/") -> None:
    with h5py.File(f, "a") as h:
        h[group].attrs[name] = value


@pytest.mark.parametrize("value, words", [
    (1.9, "schema_version = 1.9 is not an integer"),
    (np.float64(1.0), "is not an integer"),
    ("1", "is not an integer"),
    (np.array([1, 1]), "is not an integer"),
    (True, "is not an integer"),
])
def test_schema_version_must_be_an_integer(fcc, value, words):
    _attr(fcc, "schema_version", value)
    with pytest.raises(FileFormatError, match=words) as info:
        io.load(fcc)
    assert str(fcc) in str(info.value)


def test_missing_schema_version(fcc):
    with h5py.File(fcc, "a") as h:
        del h.attrs["schema_version"]
    with pytest.raises(FileFormatError, match="no schema_version"):
        io.load(fcc)


@pytest.mark.parametrize("name, value, words", [
    ("material", "[1, 2]", "attribute material must be a JSON object, got a JSON array"),
    ("material", "not json", "attribute material is not valid JSON"),
    ("material", 5, "attribute material is not JSON text"),
    ("material", '{"law": "x", "density": 1}', "attribute material"),
    ("material", '{"law": {"name": "hertz-mindlin"}, "density": []}', "attribute material"),
    ("metadata", '"text"', "attribute metadata must be a JSON object"),
])
def test_packing_attributes_must_be_json_objects(fcc, capsys, name, value, words):
    _attr(fcc, name, value, "packing")
    with pytest.raises(FileFormatError, match=words) as info:
        io.load(fcc)
    assert f"{fcc}:/packing" in str(info.value)
    assert main(["info", str(fcc)]) == 2
    assert words in _error(capsys, "info")


def test_other_corrupt_structures(fcc):
    with h5py.File(fcc, "a") as h:
        h["results/x"] = 1  # a dataset where a group is expected ...
        h["log"] = np.zeros(3)
        h["packing/contact_forces"] = 1
        h.attrs["format"] = np.array([1, 2])
    with pytest.raises(FileFormatError, match="not a quasistatic file"):
        io.load(fcc)
    _attr(fcc, "format", "quasistatic")
    for reader in (io.load_log, io.load_results, io.load):
        with pytest.raises(FileFormatError, match=str(fcc)):
            reader(fcc)


def test_a_dataset_declaring_more_than_the_file_holds(fcc):
    """A hostile file declares 24 GB of never-written positions: refused, no allocation."""
    with h5py.File(fcc, "a") as h:
        del h["packing/positions"]
        h["packing"].create_dataset("positions", shape=(10**9, 3), dtype="f8", chunks=(1024, 3))
    with pytest.raises(FileFormatError, match="positions.*bytes in a file of"):
        io.load(fcc)


def test_disk_full_names_the_file_and_keeps_the_old_one(fcc, capsys, monkeypatch):
    before = _snapshot(fcc)

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(io, "write_packing", full)
    with pytest.raises(OutputError, match="no space left on device") as info:
        io.save(fcc, lattice("sc", 2))
    assert str(fcc) in str(info.value)
    assert main([*LATTICE, "-o", str(fcc)]) == 2
    assert f"{fcc}: cannot write: no space left on device" in _error(capsys, "lattice")
    assert _snapshot(fcc) == before and sorted(p.name for p in fcc.parent.iterdir()) == [fcc.name]


def test_file_size_limit_names_the_file_and_keeps_the_old_one(fcc):
    """A real EFBIG: the CLI in a process with a 64 KiB file-size limit (RLIMIT_FSIZE)."""
    import resource

    before = _snapshot(fcc)

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, resource.RLIM_INFINITY))

    r = subprocess.run([sys.executable, "-m", "quasistatic.cli", "lattice", "fcc", "--cells", "12", "-o", str(fcc)],
                       preexec_fn=limit, capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip() == f"quasistatic lattice: error: {fcc}: cannot write: file too large (file-size limit); " \
                               "nothing was written under this name (a previous file of that name is intact)"
    assert _snapshot(fcc) == before and sorted(p.name for p in fcc.parent.iterdir()) == [fcc.name]


def test_hdf5_file_locked_by_another_process(fcc, capsys):
    """HDF5 takes a flock on open; one held elsewhere (here: on another open file description,
    as another process would) is reported as such, not as a truncated or foreign file."""
    fd = os.open(fcc, os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        with pytest.raises(FileFormatError, match="open in another process") as info:
            io.load(fcc)
        assert "truncated" not in str(info.value)
        assert main(["moduli", str(fcc)]) == 2
        msg = _error(capsys, "moduli")
        assert "open in another process" in msg and str(fcc) in msg
        assert main(["network", str(fcc), "--graphml", str(fcc.with_suffix(".graphml"))]) == 2
        assert "open in another process" in _error(capsys, "network")
    finally:
        os.close(fd)
    assert io.load(fcc).n == 32
