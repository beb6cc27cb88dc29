"""HDF5 storage: the only module that imports h5py.

Schema (version 2, documented in docs/hdf5.md)::

    /                       attrs: format = "quasistatic", schema_version = 2, library_version
    /packing                the packing of the file (for a series: the last state)
        positions (N,3) f8 m, radii (N,) f8 m, box (3,3) f8 m (columns = cell vectors)
        attrs: material (JSON), metadata (JSON)
        contact_forces/     optional: i, j (nc,) i8, image (nc,3) i8, normal_force (nc,) f8 N,
                            tangential_force (nc,3) f8 N (by i on j)
    /series/<k:06d>/        optional: further packings, same layout as /packing, attrs label
    /log/<name>             optional: 1-D arrays of a run's log, all of one length
    /results/<name>         optional: attrs json (JSON text of the result dict)

Every dataset of a quantity with a unit carries it as the attribute ``units`` (positions,
radii, box "m"; normal_force, tangential_force "N"; log columns as quasistatic.units.UNITS
lists them): for a person or another tool reading the file; the reader ignores it.
Files are written to a temporary file in the same folder, then renamed: a crash never
leaves a half-written file (:func:`atomic_path`, which also removes the stale temporaries of
killed writers and turns a full disk into OutputError).  A file that is not ours, is
truncated, has a newer schema or a malformed attribute raises :class:`FileFormatError`
naming the file.  Files of schema version 1 name some quantities otherwise (``phi``,
``zstar`` ...): their MD metadata, log columns and results are read under the names of
today (:mod:`quasistatic.vocabulary`).  The CLI checks its outputs with
:func:`guard_outputs` (never an input, never a file of another kind) and locks those of
long runs with :func:`output_lock` (docs/hdf5.md, docs/reliability.md).
"""

from __future__ import annotations

import errno
import fcntl
import hashlib
import json
import os
import re
import socket
import stat
import tempfile
import time
import warnings
from contextlib import ExitStack, contextmanager
from pathlib import Path

import h5py
import numpy as np

from . import __version__
from .box import Box
from .errors import FileFormatError, FileWarning, InputError, OutputError
from .packing import ContactForces, Material, Packing
from .units import UNITS
from .vocabulary import current_metadata, current_names

FORMAT = "quasistatic"
#: 2: the quantities under their one names (docs/concepts.md, glossary); 1 read as well.
SCHEMA_VERSION = 2

# ====================================================================== writing files safely
#: errno values that mean "no room for this file": the message says which.
_NO_ROOM = {errno.ENOSPC: "no space left on device", errno.EFBIG: "file too large (file-size limit)",
            errno.EDQUOT: "disk quota exceeded"}
#: Temporary files of a write of NAME: .NAME.<pid>-<host>.<random>.tmp (older versions: .NAME.<random>.tmp).
_HOST = hashlib.sha1(socket.gethostname().encode()).hexdigest()[:8]
#: A temporary file without a writer's pid (older versions) is stale once untouched this long (s).
LEGACY_TEMP_AGE = 3600.0


def _no_room(exc: BaseException, path: Path) -> OutputError | None:
    """The typed error for a write that failed for want of room (ENOSPC, EFBIG, EDQUOT), else None."""
    code = getattr(exc, "errno", None)
    if isinstance(exc, RuntimeError):  # h5py reports some failed writes (on close) this way
        m = re.search(r"errno = (\d+)", str(exc))
        code = int(m.group(1)) if m else None
    if isinstance(exc, (OSError, RuntimeError)) and code in _NO_ROOM:
        return OutputError(f"{path}: cannot write: {_NO_ROOM[code]}; nothing was written under this name "
                           "(a previous file of that name is intact)")
    return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def clean_stale_temporaries(path) -> list[Path]:
    """Remove the hidden temporary files of ``path`` left by writers that were killed
    (kill -9, power loss) and warn for each; return them.  A temporary file whose writer is
    alive, or that was made on another host, is never touched; one of an older version
    (no pid in its name) only once untouched for LEGACY_TEMP_AGE seconds."""
    path = Path(path)
    pattern = re.compile(rf"\.{re.escape(path.name)}\.(?:(\d+)-([0-9a-f]{{8}})\.)?[a-z0-9_]{{8}}\.tmp")
    try:
        entries = os.listdir(path.parent)
    except OSError:
        return []
    removed = []
    for entry in entries:
        m = pattern.fullmatch(entry)
        if m is None:
            continue
        tmp = path.parent / entry
        if m.group(1) is not None:
            pid = int(m.group(1))
            if m.group(2) != _HOST or _alive(pid):
                continue
            why = f"its writer, process {pid}, is gone"
        else:
            try:
                age = time.time() - tmp.stat().st_mtime
            except FileNotFoundError:
                continue
            if age < LEGACY_TEMP_AGE:
                continue
            why = f"untouched for {age / 3600:.1f} h"
        try:
            size = tmp.stat().st_size
            tmp.unlink()
        except FileNotFoundError:  # removed meanwhile by another writer
            continue
        removed.append(tmp)
        warnings.warn(f"{path}: removed {tmp.name} ({size} bytes), a temporary file left by an interrupted "
                      f"write ({why})", FileWarning, stacklevel=2)
    return removed


@contextmanager
def atomic_path(path):
    """Yield a temporary path next to ``path``; rename it onto ``path`` on success.

    The temporary file, ``.NAME.<pid>-<host>.<random>.tmp``, is removed on failure: the old
    file of that name stays as it was.  Stale temporaries of the same output (their writer
    killed) are removed first, with a warning (:func:`clean_stale_temporaries`).  A write
    that fails for want of room (disk full, file-size limit, quota) raises OutputError
    naming ``path``."""
    path = Path(path)
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        clean_stale_temporaries(path)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}-{_HOST}.", suffix=".tmp", dir=path.parent)
        os.close(fd)
        yield Path(tmp)
        # mkstemp makes the file private (0600); give it the mode a plain open() would
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)
        os.replace(tmp, path)
    except BaseException as exc:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
        err = _no_room(exc, path)
        if err is not None:
            raise err from None
        raise


# ---------------------------------------------------------------- outputs that would destroy a file
#: Output kinds and the kinds of existing file (found by :func:`file_kind`) each may replace.
#: (An old pickle checkpoint is left to the checkpoint reader, which refuses it unread and says why.)
REPLACEABLE = {
    "hdf5": {"quasistatic-hdf5"}, "checkpoint": {"zip", "pickle"}, "npz": {"zip"}, "png": {"png"}, "pdf": {"pdf"},
    "svg": {"xml"}, "graphml": {"xml"}, "vtu": {"xml"}, "text": {"text"}, "folder": set(),
}
_SUFFIX_KINDS = {".h5": "hdf5", ".hdf5": "hdf5", ".ckpt": "checkpoint", ".npz": "npz", ".png": "png",
                 ".pdf": "pdf", ".svg": "svg", ".graphml": "graphml", ".vtu": "vtu"}
_KIND_NAMES = {
    "quasistatic-hdf5": "a quasistatic HDF5 file", "hdf5": "an HDF5 file not written by quasistatic",
    "hdf5-locked": "an HDF5 file open in another process", "zip": "a zip (npz, checkpoint) archive",
    "pickle": "a Python pickle", "png": "a PNG picture", "pdf": "a PDF document",
    "xml": "an XML (GraphML, SVG) file", "text": "a text file", "binary": "a binary file",
}


def file_kind(path) -> str:
    """What an existing regular file is, from its first bytes: one of the keys of _KIND_NAMES
    (``empty`` for an empty file)."""
    with open(path, "rb") as f:
        head = f.read(4096)
    if not head:
        return "empty"
    if head.startswith(b"\x89HDF\r\n\x1a\n"):
        try:
            with h5py.File(path, "r") as h:
                ours = _text_attr(h.attrs.get("format")) == FORMAT
        except OSError as exc:
            return "hdf5-locked" if _is_lock_error(exc) else "hdf5"
        return "quasistatic-hdf5" if ours else "hdf5"
    if head.startswith((b"PK\x03\x04", b"PK\x05\x06")):
        return "zip"
    if head.startswith(b"\x89PNG\r\n\x1a\n"):
        return "png"
    if head.startswith(b"%PDF"):
        return "pdf"
    if head[:1] == b"\x80" and len(head) > 1 and head[1] in (2, 3, 4, 5):
        return "pickle"
    if b"\0" in head:
        return "binary"
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError as exc:
        if exc.start < len(head) - 3:  # not merely a character cut at the end of the block
            return "binary"
        text = head[:exc.start].decode("utf-8")
    return "xml" if text.lstrip("\ufeff \t\r\n").startswith("<") else "text"


def _same_file(a: Path, b: Path) -> bool:
    try:
        if os.path.realpath(a) == os.path.realpath(b):
            return True
        sa, sb = os.stat(a), os.stat(b)
    except (OSError, ValueError):
        return False
    return (sa.st_dev, sa.st_ino) == (sb.st_dev, sb.st_ino)


def guard_output(path, *, inputs=(), kind: str | None = None, option: str = "-o/--output") -> Path:
    """Refuse an output that would destroy a file: InputError if ``path`` is one of
    ``inputs`` (same name, or the same file through a symlink or hard link) or if it exists
    and is not a regular file of a kind an output of ``kind`` may replace (REPLACEABLE;
    ``kind`` from the suffix by default, "text" for unknown suffixes).  ``option`` names
    the option in the message.  Returns ``path`` as a Path."""
    path = Path(path)
    kind = kind or _SUFFIX_KINDS.get(path.suffix.lower(), "text")
    if kind not in REPLACEABLE:
        raise ValueError(f"guard_output: unknown kind {kind!r}")
    for inp in inputs:
        if inp is not None and _same_file(path, Path(inp)):
            how = "" if os.path.abspath(path) == os.path.abspath(inp) else " (the same file through a link)"
            raise InputError(f"{option} {path}: this is the input file {inp}{how}; writing it would destroy "
                             "the input: choose another output name")
    try:
        st = os.stat(path)
    except (FileNotFoundError, NotADirectoryError):  # nothing there to destroy (the writer says why it cannot write)
        return path
    except OSError as exc:
        raise InputError(f"{option} {path}: cannot be checked ({exc.strerror})") from None
    if kind == "folder":
        if not stat.S_ISDIR(st.st_mode):
            raise InputError(f"{option} {path}: exists and is not a folder")
        return path
    if stat.S_ISDIR(st.st_mode):
        raise InputError(f"{option} {path}: is a folder, not a file")
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f"{option} {path}: exists and is not a regular file (device, pipe or socket); "
                         "refusing to replace it")
    found = file_kind(path)
    if found == "hdf5-locked":
        raise InputError(f"{option} {path}: exists and is open in another process (HDF5 lock); refusing to "
                         "overwrite it while it is open")
    if found != "empty" and found not in REPLACEABLE[kind]:
        raise InputError(f"{option} {path}: exists and is {_KIND_NAMES[found]}, not {_describe(kind)}; "
                         "refusing to overwrite it: remove it first or choose another name")
    return path


def guard_outputs(outputs: dict, *, inputs=()) -> None:
    """:func:`guard_output` for every output of a command, ``{option: path}`` or
    ``{option: (path, kind)}`` (None paths skipped), and InputError if two of them name the
    same file (the second write would destroy the first)."""
    seen = []
    for option, spec in outputs.items():
        path, kind = spec if isinstance(spec, tuple) else (spec, None)
        if path is None:
            continue
        guard_output(path, inputs=inputs, kind=kind, option=option)
        for other, p in seen:
            if _same_file(Path(path), p):
                raise InputError(f"{option} {path}: also given as {other}; each output needs its own file")
        seen.append((option, Path(path)))


def _describe(kind: str) -> str:
    return {"hdf5": "a quasistatic HDF5 file", "checkpoint": "an md checkpoint", "npz": "an npz archive",
            "png": "a PNG picture", "pdf": "a PDF document", "svg": "an SVG picture",
            "graphml": "a GraphML file", "vtu": "a VTK (.vtu) file", "text": "a text file"}[kind]


@contextmanager
def output_lock(*paths):
    """Hold an exclusive lock on each output of ``paths`` (None skipped) for the duration of
    the block: a lock file ``.NAME.lock`` next to it holding the PID (fcntl.flock: released
    by the system even after kill -9).  A second run asking for a lock held elsewhere gets
    OutputError at once, naming the process that holds it."""
    with ExitStack() as stack:
        for p in paths:
            if p is not None:
                stack.enter_context(_lock_one(Path(p)))
        yield


@contextmanager
def _lock_one(path: Path):
    lock = path.parent / f".{path.name}.lock"
    path.parent.mkdir(parents=True, exist_ok=True)
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EAGAIN, errno.EACCES):
                os.close(fd)
                raise
            holder = os.pread(fd, 64, 0).decode("ascii", "replace").strip() or "unknown"
            os.close(fd)
            raise OutputError(f"{path}: another run (process {holder}) is writing this output now (lock file "
                              f"{lock}); wait for it to end, or choose another output") from None
        # the previous holder removes the lock file when done: make sure ours is still the one there
        try:
            here = os.stat(lock)
            mine = os.fstat(fd)
            if (here.st_dev, here.st_ino) == (mine.st_dev, mine.st_ino):
                break
        except FileNotFoundError:
            pass
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield lock
    finally:
        try:
            os.unlink(lock)
        except FileNotFoundError:
            pass
        os.close(fd)


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")


def dumps(obj) -> str:
    return json.dumps(obj, default=_json_default)


def _finite(obj):
    """Non-finite floats (an infinite residual, a missing modulus) become null: strict JSON."""
    if isinstance(obj, float):
        return obj if obj == obj and abs(obj) != float("inf") else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_finite(v) for v in obj]
    return obj


def strict_dumps(obj, **kwargs) -> str:
    """JSON of ``obj`` (numpy values included) with NaN and infinities written as null."""
    return json.dumps(_finite(json.loads(dumps(obj))), allow_nan=False, **kwargs)


def _write_dataset(group: h5py.Group, name: str, data) -> None:
    """Dataset ``name`` of ``group`` with, for a quantity of quasistatic.units.UNITS, its SI
    unit as the attribute ``units`` (for the reader's eye and other tools; never read back)."""
    ds = group.create_dataset(name, data=data)
    if name in UNITS:
        ds.attrs["units"] = UNITS[name]


def write_packing(group: h5py.Group, packing: Packing) -> None:
    """Write ``packing`` into an open HDF5 group."""
    for name, data in (("positions", packing.positions), ("radii", packing.radii), ("box", packing.box.matrix)):
        _write_dataset(group, name, data)
    group.attrs["material"] = dumps(packing.material.to_dict())
    group.attrs["metadata"] = dumps(packing.metadata)
    cf = packing.contact_forces
    if cf is not None:
        g = group.create_group("contact_forces")
        for name in ("i", "j", "image", "normal_force", "tangential_force"):
            _write_dataset(g, name, getattr(cf, name))


def _text_attr(value):
    """An HDF5 string attribute as str (None if it is not text)."""
    if isinstance(value, (bytes, np.bytes_)):
        try:
            return bytes(value).decode("utf-8")
        except UnicodeDecodeError:
            return None
    return str(value) if isinstance(value, str) else None


_JSON_TYPES = {dict: "object", list: "array", str: "string", bool: "boolean", int: "number", float: "number",
               type(None): "null"}


def _json_attr(attrs, name: str, where: str, want=dict, default: str | None = None):
    """The JSON attribute ``name`` parsed; FileFormatError naming ``where`` and the attribute
    if it is missing (without ``default``), not text, not JSON, or not of type ``want``
    (None: any JSON value)."""
    if name not in attrs:
        if default is None:
            raise FileFormatError(f"{where}: missing attribute {name}")
        raw = default
    else:
        raw = _text_attr(attrs[name])
    if raw is None:
        raise FileFormatError(f"{where}: attribute {name} is not JSON text (got {type(attrs[name]).__name__})")
    try:
        value = json.loads(raw)
    except (ValueError, RecursionError) as exc:
        raise FileFormatError(f"{where}: attribute {name} is not valid JSON ({exc})") from None
    if want is not None and not isinstance(value, want):
        raise FileFormatError(f"{where}: attribute {name} must be a JSON {_JSON_TYPES[want]}, "
                              f"got a JSON {_JSON_TYPES.get(type(value), type(value).__name__)}")
    return value


def _dataset(group, name: str, where: str):
    """The values of dataset ``name``, refused (FileFormatError) when it is not a dataset or
    declares far more data than the file holds (a hostile file must not exhaust memory)."""
    if name not in group:
        raise FileFormatError(f"{where}: missing {name}")
    d = group[name]
    if not isinstance(d, h5py.Dataset):
        raise FileFormatError(f"{where}: {name} is not a dataset")
    size = os.path.getsize(d.file.filename)
    text = d.dtype.kind in "SU" or h5py.check_string_dtype(d.dtype) is not None
    if not (d.dtype.kind in "biuf" or text) or d.nbytes > 16 * size + (1 << 20):
        raise FileFormatError(f"{where}: {name} is not an array of numbers or text of this file's size "
                              f"(dtype {d.dtype}, shape {d.shape}, {d.nbytes} bytes in a file of {size} bytes)")
    return d[()]


def read_packing(group: h5py.Group, where: str = "") -> Packing:
    """Read a packing from an open HDF5 group (``where`` names it in error messages)."""
    where = where or f"{group.file.filename}:{group.name}"
    if not isinstance(group, h5py.Group):
        raise FileFormatError(f"{where}: not a group")
    try:
        pos = _dataset(group, "positions", where)
        radii = _dataset(group, "radii", where)
        box = Box(_dataset(group, "box", where))
        try:
            material = Material.from_dict(_json_attr(group.attrs, "material", where))
        except (InputError, TypeError, ValueError) as exc:
            raise FileFormatError(f"{where}: attribute material: {exc}") from None
        metadata = _json_attr(group.attrs, "metadata", where, default="{}")
        if _schema(group.file) < 2:
            metadata = current_metadata(metadata)  # phi, z, zstar of the MD protocols
        cf = None
        if "contact_forces" in group:
            g = group["contact_forces"]
            if not isinstance(g, h5py.Group):
                raise FileFormatError(f"{where}: contact_forces is not a group")
            cf = ContactForces(*(_dataset(g, n, f"{where}/contact_forces")
                                 for n in ("i", "j", "image", "normal_force", "tangential_force")))
        return Packing(pos, radii, box, material, metadata, cf)
    except FileFormatError:
        raise
    except InputError as exc:
        raise FileFormatError(f"{where}: {exc}") from None
    except (OSError, ValueError, TypeError, KeyError) as exc:
        raise FileFormatError(f"{where}: unreadable ({exc})") from None


def _schema(f) -> int:
    """The schema version of an open file (checked by :func:`_open_checked`; ours if absent)."""
    version = f.attrs.get("schema_version")
    return int(version) if isinstance(version, (int, np.integer)) else SCHEMA_VERSION


def _is_lock_error(exc: OSError) -> bool:
    return getattr(exc, "errno", None) in (errno.EAGAIN, errno.EWOULDBLOCK) or "unable to lock file" in str(exc)


def _open_checked(path) -> h5py.File:
    path = Path(path)
    if not path.exists():
        raise FileFormatError(f"{path}: no such file")
    if path.is_file() and path.stat().st_size == 0:
        raise FileFormatError(f"{path}: empty file")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        if _is_lock_error(exc):
            raise FileFormatError(
                f"{path}: the file is open in another process, which holds its HDF5 lock; wait for it to "
                "close the file (or read it anyway with HDF5_USE_FILE_LOCKING=FALSE)"
            ) from None
        raise FileFormatError(f"{path}: not a readable HDF5 file (truncated or foreign?): {exc}") from None
    try:
        fmt = f.attrs.get("format")
        if _text_attr(fmt) != FORMAT:
            raise FileFormatError(f"{path}: not a quasistatic file (format attribute {fmt!r})")
        version = f.attrs.get("schema_version")
        if version is None:
            raise FileFormatError(f"{path}: no schema_version attribute")
        if isinstance(version, (bool, np.bool_)) or not isinstance(version, (int, np.integer)):
            shown = version.item() if isinstance(version, np.generic) else version
            raise FileFormatError(f"{path}: attribute schema_version = {shown!r} is not an integer")
        version = int(version)
        if version > SCHEMA_VERSION:
            raise FileFormatError(
                f"{path}: schema version {version} is newer than this library's ({SCHEMA_VERSION}); "
                "upgrade quasistatic"
            )
        if version < 1:
            raise FileFormatError(f"{path}: invalid schema version {version}")
    except BaseException:
        f.close()
        raise
    return f


def _subgroup(f, name: str, path) -> dict:
    """Group ``name`` of an open file, as a mapping (empty if absent); FileFormatError if it is no group."""
    if name not in f:
        return {}
    g = f[name]
    if not isinstance(g, h5py.Group):
        raise FileFormatError(f"{path}: /{name} is not a group")
    return g


def save(path, packing: Packing, *, series=(), labels=None, log: dict | None = None, results: dict | None = None):
    """Write a file holding ``packing`` (and optionally a series of further states, a run log
    of equal-length 1-D arrays, and named result dicts), atomically."""
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = FORMAT
            f.attrs["schema_version"] = SCHEMA_VERSION
            f.attrs["library_version"] = __version__
            write_packing(f.create_group("packing"), packing)
            if series:
                s = f.create_group("series")
                for k, p in enumerate(series):
                    g = s.create_group(f"{k:06d}")
                    write_packing(g, p)
                    g.attrs["label"] = str(labels[k]) if labels is not None else str(k)
            if log:
                g = f.create_group("log")
                for name, values in log.items():
                    _write_dataset(g, name, np.asarray(values))
            if results:
                g = f.create_group("results")
                for name, value in results.items():
                    g.create_group(name).attrs["json"] = dumps(value)


def load(path, index: int | None = None) -> Packing:
    """Read the packing of a file, or state ``index`` of its series (negative from the end)."""
    with _open_checked(path) as f:
        if index is None:
            if "packing" not in f:
                raise FileFormatError(f"{path}: no /packing group")
            return read_packing(f["packing"], f"{path}:/packing")
        series = _subgroup(f, "series", path)
        keys = sorted(series.keys())
        if not keys:
            raise FileFormatError(f"{path}: no /series in file")
        try:
            key = keys[index]
        except IndexError:
            raise InputError(f"{path}: series index {index} out of range (0..{len(keys) - 1})") from None
        return read_packing(series[key], f"{path}:/series/{key}")


def load_series(path) -> tuple[list[Packing], list[str]]:
    """All packings of a file's series with their labels (empty if it has none)."""
    with _open_checked(path) as f:
        series = _subgroup(f, "series", path)
        keys = sorted(series.keys())
        packs = [read_packing(series[k], f"{path}:/series/{k}") for k in keys]
        labels = [_text_attr(series[k].attrs.get("label", k)) or k for k in keys]
        return packs, labels


def load_log(path) -> dict:
    """The run log of a file: name -> 1-D array (empty dict if none)."""
    with _open_checked(path) as f:
        log = _subgroup(f, "log", path)
        columns = {k: _dataset(log, k, f"{path}:/log") for k in log}
        return columns if _schema(f) >= 2 else current_names(columns, recursive=False)


def load_results(path) -> dict:
    """Named result dicts stored in a file."""
    with _open_checked(path) as f:
        res = _subgroup(f, "results", path)
        results = {k: _json_attr(res[k].attrs, "json", f"{path}:/results/{k}", want=None) for k in res}
        return results if _schema(f) >= 2 else {k: current_names(v) for k, v in results.items()}


def is_quasistatic_file(path) -> bool:
    """True if ``path`` is an HDF5 file written by quasistatic (any schema version)."""
    try:
        with h5py.File(path, "r") as f:
            return _text_attr(f.attrs.get("format")) == FORMAT
    except (OSError, ValueError):
        return False
