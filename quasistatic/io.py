"""HDF5 storage: the only module that imports h5py.

Schema (version 1, documented in docs/hdf5.md)::

    /                       attrs: format = "quasistatic", schema_version = 1, library_version
    /packing                the packing of the file (for a series: the last state)
        positions (N,3) f8 m, radii (N,) f8 m, box (3,3) f8 m (columns = cell vectors)
        attrs: material (JSON), metadata (JSON)
        contact_forces/     optional: i, j (nc,) i8, image (nc,3) i8, normal_force (nc,) f8 N,
                            tangential_force (nc,3) f8 N (by i on j)
    /series/<k:06d>/        optional: further packings, same layout as /packing, attrs label
    /log/<name>             optional: 1-D arrays of a run's log, all of one length
    /results/<name>         optional: attrs json (JSON text of the result dict)

Files are written to a temporary file in the same folder, then renamed: a crash never
leaves a half-written file.  A file that is not ours, is truncated, or has a newer schema
raises :class:`FileFormatError` naming the file.
"""

from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

import h5py
import numpy as np

from . import __version__
from .box import Box
from .errors import FileFormatError, InputError
from .packing import ContactForces, Material, Packing

FORMAT = "quasistatic"
SCHEMA_VERSION = 1


@contextmanager
def atomic_path(path):
    """Yield a temporary path next to ``path``; rename it onto ``path`` on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        # mkstemp makes the file private (0600); give it the mode a plain open() would
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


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


def write_packing(group: "h5py.Group", packing: Packing) -> None:
    """Write ``packing`` into an open HDF5 group."""
    group.create_dataset("positions", data=packing.positions)
    group.create_dataset("radii", data=packing.radii)
    group.create_dataset("box", data=packing.box.matrix)
    group.attrs["material"] = dumps(packing.material.to_dict())
    group.attrs["metadata"] = dumps(packing.metadata)
    cf = packing.contact_forces
    if cf is not None:
        g = group.create_group("contact_forces")
        for name in ("i", "j", "image", "normal_force", "tangential_force"):
            g.create_dataset(name, data=getattr(cf, name))


def read_packing(group: "h5py.Group", where: str = "") -> Packing:
    """Read a packing from an open HDF5 group (``where`` names it in error messages)."""
    where = where or f"{group.file.filename}:{group.name}"
    try:
        pos = group["positions"][()]
        radii = group["radii"][()]
        box = Box(group["box"][()])
        material = Material.from_dict(json.loads(group.attrs["material"]))
        metadata = json.loads(group.attrs.get("metadata", "{}"))
        cf = None
        if "contact_forces" in group:
            g = group["contact_forces"]
            cf = ContactForces(*(g[n][()] for n in ("i", "j", "image", "normal_force", "tangential_force")))
        return Packing(pos, radii, box, material, metadata, cf)
    except KeyError as exc:
        raise FileFormatError(f"{where}: missing {exc.args[0] if exc.args else 'field'}") from None
    except InputError as exc:
        raise FileFormatError(f"{where}: {exc}") from None
    except (OSError, ValueError) as exc:
        raise FileFormatError(f"{where}: unreadable ({exc})") from None


def _open_checked(path) -> "h5py.File":
    path = Path(path)
    if not path.exists():
        raise FileFormatError(f"{path}: no such file")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise FileFormatError(f"{path}: not a readable HDF5 file (truncated or foreign?): {exc}") from None
    fmt = f.attrs.get("format")
    if fmt != FORMAT:
        f.close()
        raise FileFormatError(f"{path}: not a quasistatic file (format attribute {fmt!r})")
    version = int(f.attrs.get("schema_version", -1))
    if version > SCHEMA_VERSION:
        f.close()
        raise FileFormatError(
            f"{path}: schema version {version} is newer than this library's ({SCHEMA_VERSION}); upgrade quasistatic"
        )
    if version < 1:
        f.close()
        raise FileFormatError(f"{path}: invalid schema version {version}")
    return f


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
                    g.create_dataset(name, data=np.asarray(values))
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
        keys = sorted(f.get("series", {}).keys())
        if not keys:
            raise FileFormatError(f"{path}: no /series in file")
        try:
            key = keys[index]
        except IndexError:
            raise InputError(f"{path}: series index {index} out of range (0..{len(keys) - 1})") from None
        return read_packing(f["series"][key], f"{path}:/series/{key}")


def load_series(path) -> tuple[list[Packing], list[str]]:
    """All packings of a file's series with their labels (empty if it has none)."""
    with _open_checked(path) as f:
        keys = sorted(f.get("series", {}).keys())
        packs = [read_packing(f["series"][k], f"{path}:/series/{k}") for k in keys]
        labels = [str(f["series"][k].attrs.get("label", k)) for k in keys]
        return packs, labels


def load_log(path) -> dict:
    """The run log of a file: name -> 1-D array (empty dict if none)."""
    with _open_checked(path) as f:
        return {k: v[()] for k, v in f.get("log", {}).items()}


def load_results(path) -> dict:
    """Named result dicts stored in a file."""
    with _open_checked(path) as f:
        return {k: json.loads(g.attrs["json"]) for k, g in f.get("results", {}).items()}


def is_quasistatic_file(path) -> bool:
    """True if ``path`` is an HDF5 file written by quasistatic (any schema version)."""
    try:
        with h5py.File(path, "r") as f:
            return f.attrs.get("format") == FORMAT
    except (OSError, ValueError):
        return False
