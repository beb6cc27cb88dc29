"""Checkpoints of MD runs: a zip archive of ``.npy`` arrays and a JSON header, written
atomically (io.atomic_path).  Reading one can never run code: no pickle anywhere.

A checkpoint holds the complete engine state (positions, velocities, cell, neighbour list,
tangential springs, controller and FIRE variables), the protocol phase, the log and the
results so far, so a resumed run continues bit for bit.  It is a restart file, not a data
format (results are stored with quasistatic.io.save), but it is versioned and checked like
the packing files.  Layout (an ``np.savez`` archive, readable with
``np.load(path, allow_pickle=False)``)::

    header.json   {"magic": "quasistatic-md-checkpoint", "format_version": 2,
                   "library_version": ..., "state": NODE}
    a<k>.npy      the arrays NODE refers to (stored, not compressed; no object dtype)

NODE is JSON: null, booleans, strings, integers and finite floats stand for themselves,
a JSON list for a Python list, and an object with one ``$`` key for everything else::

    {"$dict": {key: NODE}}             dict with string keys
    {"$tuple": [NODE, ...]}            tuple
    {"$float": "nan" | "inf" | "-inf"} non-finite float
    {"$scalar": DTYPE, "value": NODE}  numpy scalar (bool, int, float)
    {"$array": "a<k>"}                 numpy array
    {"$numbers": "a<k>", "numpy": "a<k>" | null}
                                       long list of Python and numpy 64-bit numbers (a run
                                       log): their values, and which of them were numpy scalars
    {"$object": NAME, "fields": NODE}  one of the classes of _OBJECTS (Packing, Box,
                                       Material, ContactForces, a contact law), rebuilt by
                                       its own constructor from its fields: no generic
                                       class loader

Format version 1 was a pickle; such a file is refused unread (a pickle can run code).
"""

from __future__ import annotations

import json
import math
import zipfile
from pathlib import Path

import numpy as np

from .. import __version__
from ..box import Box
from ..errors import FileFormatError, InputError
from ..io import atomic_path
from ..laws import Law, law_from_dict
from ..packing import ContactForces, Material, Packing

MAGIC = "quasistatic-md-checkpoint"
FORMAT_VERSION = 2
_HEADER = "header.json"
#: Lists of numbers at least this long are stored as one array (run logs), shorter ones in the header.
_NUMBERS_MIN = 16
#: Bounds of what a reader accepts before allocating: header size, member count.
_MAX_HEADER_BYTES = 64 << 20
_MAX_MEMBERS = 100_000


def _fields_packing(p: Packing) -> dict:
    return {"positions": p.positions, "radii": p.radii, "box": p.box, "material": p.material,
            "metadata": p.metadata, "contact_forces": p.contact_forces}


def _fields_contact_forces(c: ContactForces) -> dict:
    return {n: getattr(c, n) for n in ("i", "j", "image", "normal_force", "tangential_force")}


#: The only classes a checkpoint may hold: name -> (class, fields of an object, constructor from fields).
_OBJECTS = {
    "Packing": (Packing, _fields_packing, lambda d: Packing(**d)),
    "Box": (Box, lambda b: {"matrix": b.matrix}, lambda d: Box(d["matrix"])),
    "Material": (Material, lambda m: {"law": m.law, "density": m.density, "name": m.name},
                 lambda d: Material(d["law"], d["density"], d["name"])),
    "ContactForces": (ContactForces, _fields_contact_forces, lambda d: ContactForces(**d)),
    "Law": (Law, lambda law: law.to_dict(), law_from_dict),
}

_ARRAY_KINDS = "biufc"  # bool, integers, floats, complex: never object dtype
_SCALARS = (np.bool_, np.integer, np.floating)


# ====================================================================== writing
class _Encoder:
    def __init__(self):
        self.arrays: dict[str, np.ndarray] = {}

    def array(self, a: np.ndarray, where: str) -> str:
        if a.dtype.kind not in _ARRAY_KINDS:
            raise TypeError(f"checkpoint: {where}: arrays of dtype {a.dtype} are not storable")
        name = f"a{len(self.arrays)}"
        self.arrays[name] = a
        return name

    def node(self, o, where: str):
        if o is None or isinstance(o, (bool, str)):
            return o
        if type(o) is int:
            return o
        if type(o) is float:
            if math.isfinite(o):
                return o
            return {"$float": "nan" if o != o else ("inf" if o > 0 else "-inf")}
        if isinstance(o, np.ndarray):
            return {"$array": self.array(o, where)}
        if isinstance(o, _SCALARS):
            return {"$scalar": o.dtype.str, "value": self.node(o.item(), where)}
        if isinstance(o, dict):
            bad = [k for k in o if not isinstance(k, str)]
            if bad:
                raise TypeError(f"checkpoint: {where}: dict key {bad[0]!r} is not a string")
            return {"$dict": {k: self.node(v, f"{where}/{k}") for k, v in o.items()}}
        if type(o) is list:
            numbers = self.numbers(o, where)
            if numbers is not None:
                return numbers
            return [self.node(v, f"{where}[{k}]") for k, v in enumerate(o)]
        if type(o) is tuple:
            return {"$tuple": [self.node(v, f"{where}[{k}]") for k, v in enumerate(o)]}
        for name, (cls, fields, _) in _OBJECTS.items():
            if isinstance(o, cls):
                return {"$object": name, "fields": self.node(fields(o), f"{where}.{name}")}
        raise TypeError(f"checkpoint: {where}: objects of type {type(o).__name__} are not storable")

    def numbers(self, values: list, where: str):
        """A long list of only floats (float, np.float64) or only ints (int, np.int64) as one array."""
        if len(values) < _NUMBERS_MIN:
            return None
        kinds = {type(v) for v in values}
        for py, npt in ((float, np.float64), (int, np.int64)):
            if kinds <= {py, npt}:
                arr = np.array(values, dtype=npt)
                mask = None
                if npt in kinds:
                    mask = self.array(np.array([type(v) is npt for v in values]), where)
                return {"$numbers": self.array(arr, where), "numpy": mask}
        return None


def save_checkpoint(path, state: dict) -> None:
    """Write ``state`` (nested dicts, lists, tuples of numbers, strings, numpy arrays and
    scalars, and the objects of _OBJECTS) to ``path`` atomically; TypeError for anything else."""
    enc = _Encoder()
    header = {"magic": MAGIC, "format_version": FORMAT_VERSION, "library_version": __version__,
              "state": enc.node(state, "state")}
    text = json.dumps(header, allow_nan=False).encode()
    with atomic_path(path) as tmp:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
            zf.writestr(_HEADER, text)
            for name, arr in enc.arrays.items():
                with zf.open(f"{name}.npy", "w", force_zip64=True) as f:
                    np.lib.format.write_array(f, np.asanyarray(arr), allow_pickle=False)


# ====================================================================== reading
class _Decoder:
    def __init__(self, path: Path, zf: zipfile.ZipFile):
        self.path = path
        self.zf = zf
        self.infos = {i.filename: i for i in zf.infolist()}

    def bad(self, where: str, what: str) -> FileFormatError:
        return FileFormatError(f"{self.path}: corrupt md checkpoint at {where}: {what}")

    def array(self, name, where: str) -> np.ndarray:
        info = self.infos.get(f"{name}.npy") if isinstance(name, str) else None
        if info is None:
            raise self.bad(where, f"array {name!r} is missing")
        with self.zf.open(info) as f:
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(f)
            elif version == (2, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(f)
            else:
                raise self.bad(where, f"array {name} has .npy version {version}")
            if dtype.hasobject or dtype.kind not in _ARRAY_KINDS:
                raise self.bad(where, f"array {name} has dtype {dtype}, not a number type")
            nbytes = math.prod(shape) * dtype.itemsize
            if nbytes != info.file_size - f.tell():
                raise self.bad(where, f"array {name} of shape {shape} does not match its stored size")
            data = f.read(nbytes)
        arr = np.frombuffer(data, dtype=dtype)
        arr = arr.reshape(shape[::-1]).T if fortran else arr.reshape(shape)
        return arr.copy(order="K")

    def node(self, n, where: str):
        if n is None or isinstance(n, (bool, str, int, float)):
            return n
        if isinstance(n, list):
            return [self.node(v, f"{where}[{k}]") for k, v in enumerate(n)]
        if not isinstance(n, dict) or len(n) not in (1, 2):
            raise self.bad(where, f"unexpected node {str(n)[:60]}")
        tag = next(iter(n))
        if tag == "$dict" and len(n) == 1 and isinstance(n[tag], dict):
            return {k: self.node(v, f"{where}/{k}") for k, v in n[tag].items()}
        if tag == "$tuple" and len(n) == 1 and isinstance(n[tag], list):
            return tuple(self.node(v, f"{where}[{k}]") for k, v in enumerate(n[tag]))
        if tag == "$float" and len(n) == 1 and n[tag] in ("nan", "inf", "-inf"):
            return float(n[tag])
        if tag == "$array" and len(n) == 1:
            return self.array(n[tag], where)
        if tag == "$scalar" and set(n) == {"$scalar", "value"} and isinstance(n[tag], str):
            try:
                dtype = np.dtype(n[tag])
            except TypeError:
                dtype = None
            value = self.node(n["value"], where)
            if dtype is None or dtype.kind not in "biuf" or not isinstance(value, (bool, int, float)):
                raise self.bad(where, f"bad numpy scalar {str(n)[:60]}")
            return dtype.type(value)
        if tag == "$numbers" and set(n) == {"$numbers", "numpy"}:
            arr = self.array(n[tag], where)
            if arr.ndim != 1 or arr.dtype not in (np.float64, np.int64):
                raise self.bad(where, "a list of numbers must be a 1-D float64 or int64 array")
            out = arr.tolist()
            if n["numpy"] is not None:
                mask = self.array(n["numpy"], where)
                if mask.shape != arr.shape or mask.dtype != np.bool_:
                    raise self.bad(where, "the numpy mask of a list of numbers does not match it")
                for k in np.flatnonzero(mask):
                    out[k] = arr[k]
            return out
        if tag == "$object" and set(n) == {"$object", "fields"} and n[tag] in _OBJECTS:
            fields = self.node(n["fields"], f"{where}.{n[tag]}")
            if not isinstance(fields, dict):
                raise self.bad(where, f"the fields of a {n[tag]} must be a dict")
            try:
                return _OBJECTS[n[tag]][2](fields)
            except (InputError, TypeError, KeyError, ValueError) as exc:
                raise self.bad(where, f"invalid {n[tag]} ({exc})") from None
        raise self.bad(where, f"unexpected node {str(n)[:60]}")


def _refuse_foreign(path: Path, head: bytes) -> None:
    if head[:1] == b"\x80" and len(head) > 1 and 2 <= head[1] <= 5:
        raise FileFormatError(
            f"{path}: an old pickle md checkpoint (format 1), refused without being read: a pickle can "
            "run arbitrary code. Delete it (the run then starts again from the beginning), or resume it "
            "with the quasistatic version that wrote it if you trust the file"
        )
    if head[:4] != b"PK\x03\x04":
        raise FileFormatError(f"{path}: not an md checkpoint (not a zip archive)")


def load_checkpoint(path) -> dict:
    """The state saved by :func:`save_checkpoint`; FileFormatError naming ``path`` if it is
    not one (an old pickle checkpoint included), of a newer format, or corrupt."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(4)
        _refuse_foreign(path, head)
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
            names = [i.filename for i in infos]
            if len(infos) > _MAX_MEMBERS or len(set(names)) != len(names):
                raise FileFormatError(f"{path}: not an md checkpoint (too many or duplicate members)")
            if any(i.compress_type != zipfile.ZIP_STORED or i.flag_bits & 0x1 for i in infos):
                raise FileFormatError(f"{path}: not an md checkpoint (compressed or encrypted members)")
            if _HEADER not in names:
                raise FileFormatError(f"{path}: not an md checkpoint (no {_HEADER})")
            if zf.getinfo(_HEADER).file_size > _MAX_HEADER_BYTES:
                raise FileFormatError(f"{path}: not an md checkpoint ({_HEADER} too large)")
            try:
                header = json.loads(zf.read(_HEADER).decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError) as exc:
                raise FileFormatError(f"{path}: not an md checkpoint ({_HEADER}: {exc})") from None
            if not isinstance(header, dict) or header.get("magic") != MAGIC:
                raise FileFormatError(f"{path}: not an md checkpoint (no magic {MAGIC!r})")
            version = header.get("format_version")
            if type(version) is not int or version < 2:
                raise FileFormatError(f"{path}: md checkpoint: invalid format_version {version!r}")
            if version > FORMAT_VERSION:
                raise FileFormatError(
                    f"{path}: md checkpoint format {version} is newer than this library's ({FORMAT_VERSION}; "
                    f"written by quasistatic {header.get('library_version')}); upgrade quasistatic"
                )
            state = _Decoder(path, zf).node(header.get("state"), "state")
    except FileFormatError:
        raise
    except (OSError, zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, ValueError, RecursionError) as exc:
        raise FileFormatError(f"{path}: not a readable md checkpoint ({exc})") from None
    if not isinstance(state, dict):
        raise FileFormatError(f"{path}: corrupt md checkpoint: the state is not a dict")
    return state
