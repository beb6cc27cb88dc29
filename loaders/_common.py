"""Shared machinery of the readers: text files with line numbers, checked numeric blocks,
the box option, and the construction of a validated, wrapped :class:`Packing`.

Every error a reader raises on purpose is a :class:`FileFormatError` whose message starts
with ``"<file>, line <k>: "`` (or ``"<file>: "`` when no line applies).
"""

from __future__ import annotations

import gzip
import math
import zlib
from dataclasses import replace
from pathlib import Path

import numpy as np

from quasistatic import __version__ as library_version
from quasistatic.box import Box
from quasistatic.errors import FileFormatError, InputError
from quasistatic.laws import Law, parse_law
from quasistatic.packing import ContactForces, Material, Packing

#: Fractional coordinates of wrapped-coordinate files must lie in [-FAR, 1 + FAR).
FAR = 1.0


class TextFile:
    """The lines of a (possibly gzip-compressed) text file, kept with their numbers.

    ``lines[k]`` is line ``k + 1`` of the file, without its end-of-line characters.
    Binary content (NUL bytes, invalid UTF-8) raises FileFormatError naming the line.
    """

    def __init__(self, path):
        self.path = Path(path)
        try:
            data = self.path.read_bytes()
        except FileNotFoundError:
            raise FileFormatError(f"{self.path}: no such file") from None
        except IsADirectoryError:
            raise FileFormatError(f"{self.path}: is a directory, not a file") from None
        if data[:2] == b"\x1f\x8b":
            try:
                data = gzip.decompress(data)
            except (OSError, EOFError, zlib.error) as exc:
                raise FileFormatError(f"{self.path}: corrupt gzip data ({exc})") from None
        nul = data.find(b"\x00")
        if nul >= 0:
            raise self.error(data.count(b"\n", 0, nul) + 1, "binary data (NUL byte): not a text file, or corrupt")
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            line = data.count(b"\n", 0, exc.start) + 1
            raise self.error(line, f"binary data (byte 0x{data[exc.start]:02x}): not a text file, or corrupt") from None
        lines = text.split("\n")
        if lines and lines[-1] == "":
            lines.pop()
        self.lines = [ln.rstrip("\r") for ln in lines]

    def __len__(self) -> int:
        return len(self.lines)

    def error(self, line: int | None, message: str) -> FileFormatError:
        """FileFormatError for 1-based ``line`` (None: the whole file)."""
        where = f"{self.path}" if line is None else f"{self.path}, line {line}"
        return FileFormatError(f"{where}: {message}")

    def need(self, index: int, what: str) -> str:
        """Line at 0-based ``index``; error 'truncated' if the file ends before it."""
        if index >= len(self.lines):
            raise self.error(len(self.lines) + 1, f"unexpected end of file: expected {what} (file truncated?)")
        return self.lines[index]

    def number(self, index: int, what: str, kind=float, count: int | None = None):
        """The number(s) on line ``index``: ``count`` of them (None: exactly one, returned bare)."""
        toks = self.need(index, what).split()
        n = 1 if count is None else count
        if len(toks) < n:
            raise self.error(index + 1, f"expected {n} number(s) for {what}, found {len(toks)}")
        vals = [self.parse(t, index, what, kind) for t in toks[:n]]
        return vals[0] if count is None else vals

    def parse(self, token: str, index: int, what: str, kind=float):
        try:
            v = kind(token)
        except ValueError:
            raise self.error(index + 1, f"{what}: {token!r} is not {'an integer' if kind is int else 'a number'}") from None
        if kind is float and not math.isfinite(v):
            raise self.error(index + 1, f"{what}: non-finite value {token!r}")
        return v

    def table(self, start: int, count: int, ncols: int | None, what: str, sep: str | None = None,
              comment: str | None = None) -> np.ndarray:
        """Tokens (count, ncols) of lines ``start .. start+count-1`` as a string array.

        Every line must have exactly ``ncols`` tokens (None: as many as the first line);
        ``sep`` splits (default whitespace), text after ``comment`` is dropped.
        """
        if start + count > len(self.lines):
            have = max(len(self.lines) - start, 0)
            raise self.error(
                len(self.lines) + 1, f"unexpected end of file: {what}: expected {count} lines, found {have} (file truncated?)"
            )
        lines = self.lines[start:start + count]
        if comment:
            lines = [ln.split(comment, 1)[0] for ln in lines]
        rows = [ln.split(sep) if sep else ln.split() for ln in lines]
        if sep:
            rows = [[t.strip() for t in r] for r in rows]
        if ncols is None:
            ncols = len(rows[0]) if rows else 0
        for off, r in enumerate(rows):
            if len(r) != ncols:
                raise self.error(start + off + 1, f"{what}: expected {ncols} columns, found {len(r)}")
        if count == 0:
            return np.zeros((0, ncols), dtype=str)
        return np.array(rows, dtype=str)

    def floats(self, tokens: np.ndarray, start: int, names) -> np.ndarray:
        """Float array (count, len(names)) from string ``tokens`` (count, len(names)); finite.

        ``start`` is the 0-based line of the first row, ``names`` the column names (for errors).
        """
        try:
            vals = tokens.astype(float)
        except ValueError:
            for r, row in enumerate(tokens):
                for c, tok in enumerate(row):
                    try:
                        float(tok)
                    except ValueError:
                        raise self.error(start + r + 1, f"column {names[c]}: {tok!r} is not a number") from None
            vals = np.array([[float(t) for t in row] for row in tokens], dtype=float).reshape(tokens.shape)
        bad = ~np.isfinite(vals)
        if bad.any():
            r, c = np.argwhere(bad)[0]
            raise self.error(start + int(r) + 1, f"column {names[c]}: non-finite value {tokens[r, c]!r}")
        return vals

    def integers(self, values: np.ndarray, start: int, name: str) -> np.ndarray:
        """int64 array from float ``values`` (n,), which must be whole numbers."""
        bad = (values != np.round(values)) | (np.abs(values) > 2.0**53)
        if bad.any():
            r = int(np.argmax(bad))
            raise self.error(start + r + 1, f"column {name}: {values[r]!r} is not an integer")
        return values.astype(np.int64)


def check_unique_ids(tf: TextFile, ids: np.ndarray, start: int, what: str = "atom id") -> None:
    """Error naming both lines if an id appears twice (rows start at 0-based line ``start``)."""
    order = np.argsort(ids, kind="stable")
    dup = np.nonzero(np.diff(ids[order]) == 0)[0]
    if dup.size:
        a, b = order[dup[0]], order[dup[0] + 1]
        raise tf.error(start + int(b) + 1, f"{what} {int(ids[a])} appears twice (lines {start + a + 1} and {start + b + 1})")


def make_box(matrix) -> Box:
    """Box from a (3, 3) matrix (columns = cell vectors, m), refusing absurd magnitudes
    (beyond 1e30 m) before any arithmetic can overflow."""
    h = np.asarray(matrix, dtype=float)
    if h.shape != (3, 3) or not np.all(np.isfinite(h)):
        raise InputError(f"box: expected 9 finite numbers, got {h.tolist()}")
    if np.abs(h).max() > 1e30:
        raise InputError(f"box: cell vectors of absurd length ({np.abs(h).max():.3g} m)")
    try:
        return Box(h)
    except (OverflowError, ZeroDivisionError, FloatingPointError) as exc:  # pragma: no cover - guarded above
        raise InputError(f"box: {exc}") from None


def parse_box(value) -> Box:
    """A Box from an option: a Box, a (3, 3) matrix (columns = cell vectors), one length (cube),
    three lengths, or nine numbers ``ax ay az bx by bz cx cy cz`` (the cell vectors a, b, c),
    as numbers or a string separated by spaces or commas."""
    if isinstance(value, Box):
        return value
    if isinstance(value, str):
        try:
            nums = [float(t) for t in value.replace(",", " ").split()]
        except ValueError:
            raise InputError(f"box={value!r}: expected 1, 3 or 9 numbers") from None
    else:
        arr = np.asarray(value, dtype=float)
        if arr.shape == (3, 3):
            return make_box(arr)
        nums = list(np.atleast_1d(arr).ravel())
    if not all(math.isfinite(v) for v in nums):
        raise InputError(f"box={value!r}: non-finite number")
    if len(nums) == 1:
        if nums[0] <= 0:
            raise InputError(f"box={value!r}: side must be positive")
        return make_box(np.eye(3) * nums[0])
    if len(nums) == 3:
        if min(nums) <= 0:
            raise InputError(f"box={value!r}: sides must be positive")
        return make_box(np.diag(nums))
    if len(nums) == 9:
        return make_box(np.array(nums).reshape(3, 3).T)
    raise InputError(f"box={value!r}: expected 1, 3 or 9 numbers, got {len(nums)}")


def make_material(law=None, density=None, file_density=None, name=None) -> Material:
    """Material from the ``law`` option (Law or text, default glass Hertz–Mindlin), the ``density``
    option (kg/m³), else the density the file gave, else 2500 kg/m³."""
    if law is None:
        base = Material.glass()
        law_obj = base.law
    else:
        law_obj = parse_law(law) if isinstance(law, str) else law
        if not isinstance(law_obj, Law.__args__):
            raise InputError(f"law: expected a contact law or its text form, got {type(law).__name__}")
    rho = density if density is not None else (file_density if file_density is not None else 2500.0)
    if name is None:
        name = "glass" if law is None and density is None and file_density is None else ""
    return Material(law_obj, float(rho), name)


def uniform_density(tf: TextFile, rho: np.ndarray, volumes: np.ndarray) -> float:
    """Solid density from per-grain densities (n,) kg/m³: the mass-weighted mean; error if
    they differ by more than 1e-6 relative (one material per packing)."""
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        mean = float(np.sum(rho * volumes) / np.sum(volumes))
    if not (np.isfinite(mean) and np.all(np.isfinite(rho))):
        raise tf.error(None, "grain densities (mass / volume) are not finite: radii or masses absurd")
    if rho.size and (rho.max() - rho.min()) > 1e-6 * abs(mean):
        raise tf.error(None, f"grain densities differ ({rho.min():.6g} to {rho.max():.6g} kg/m3); "
                             "a packing has one material: give density=... to override")
    return mean


def build_packing(tf: TextFile, positions, radii, box_matrix, *, rows, box_line: int | None,
                  unwrapped: bool = False, material: Material, metadata: dict,
                  contact_forces: ContactForces | None = None) -> Packing:
    """Validated Packing with positions (N, 3) m wrapped into the cell.

    ``rows`` (N,) are the 1-based file lines of the grains, ``box_line`` that of the box, both
    for error messages.  Unless ``unwrapped``, a grain more than one cell outside the box is
    an error (a wrong box or wrong units, far likelier than a real grain there).
    Contact images of ``contact_forces`` are taken relative to the given positions and
    adjusted to the wrapped ones.
    """
    positions = np.asarray(positions, dtype=float)
    radii = np.asarray(radii, dtype=float)
    rows = np.asarray(rows)
    if positions.shape[0] == 0:
        raise tf.error(None, "no grains in the file")
    bad = ~(radii > 0)
    if bad.any():
        k = int(np.argmax(bad))
        raise tf.error(int(rows[k]), f"radius must be positive, got {radii[k]!r}")
    try:
        box = make_box(box_matrix)
    except InputError as exc:
        raise tf.error(box_line, f"invalid box: {exc}") from None
    big = ~np.all(np.abs(positions) < 1e9 * float(np.abs(box.matrix).max()), axis=1)
    if big.any():
        k = int(np.argmax(big))
        raise tf.error(int(rows[k]), f"grain at {positions[k].tolist()}: absurdly far from the cell")
    if not np.all(radii < 1e9 * float(np.abs(box.matrix).max())):
        k = int(np.argmax(~(radii < 1e9 * float(np.abs(box.matrix).max()))))
        raise tf.error(int(rows[k]), f"radius {radii[k]!r} absurdly large for the cell")
    s = box.fractional(positions)
    huge = ~np.all(np.abs(s) < 1e9, axis=1)
    if huge.any():
        k = int(np.argmax(huge))
        raise tf.error(int(rows[k]), f"grain at fractional coordinates {s[k].tolist()}: absurdly far from the cell")
    if not unwrapped:
        far = np.any((s < -FAR) | (s >= 1.0 + FAR), axis=1)
        if far.any():
            k = int(np.argmax(far))
            raise tf.error(
                int(rows[k]),
                f"grain at fractional coordinates {np.round(s[k], 3).tolist()} lies more than one cell "
                f"outside the box given at line {box_line}: wrong box, wrong units, or unwrapped coordinates",
            )
    shift = np.floor(s)
    s = s - shift
    s[s >= 1.0] = 0.0
    pos = box.cartesian(s)
    if contact_forces is not None and len(contact_forces):
        sh = shift.astype(np.int64)
        contact_forces = replace(contact_forces, image=contact_forces.image + sh[contact_forces.j] - sh[contact_forces.i])
    try:
        return Packing(pos, radii, box, material, metadata, contact_forces)
    except InputError as exc:
        raise tf.error(box_line, str(exc)) from None


def source_metadata(tf: TextFile, fmt: str, units, **extra) -> dict:
    """The ``metadata["source"]`` entry every loader records."""
    d = {"file": str(tf.path), "format": fmt, "units": units.name, "reader": f"quasistatic {library_version} loaders"}
    d.update({k: v for k, v in extra.items() if v is not None})
    return d


def source_of(packing: Packing) -> dict:
    """The loader's provenance dict ``metadata["source"]`` ({} if absent or not a loader's)."""
    src = packing.metadata.get("source")
    return src if isinstance(src, dict) else {}


def atom_index(tf: TextFile, packing: Packing, ids: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Packing indices (n,) of the file ids (n,), via ``metadata['source']['ids']`` (the sorted
    ids of the grains; absent means ids 1..N in order).  Error naming the line if unknown."""
    known = source_of(packing).get("ids")
    if known is None:
        idx = ids - 1
        bad = (idx < 0) | (idx >= packing.n)
    else:
        known = np.asarray(known, dtype=np.int64)
        pos = np.searchsorted(known, ids)
        pos = np.minimum(pos, len(known) - 1)
        bad = known[pos] != ids
        idx = pos
    if bad.any():
        k = int(np.argmax(bad))
        raise tf.error(int(rows[k]), f"atom id {int(ids[k])} is not a grain of the packing (wrong file or wrong step?)")
    return idx.astype(np.int64)


def ids_metadata(sorted_ids: np.ndarray):
    """None if the sorted ids are 1..N, else the list (recorded so force files can be mapped)."""
    n = len(sorted_ids)
    if n and sorted_ids[0] == 1 and sorted_ids[-1] == n:
        return None
    return [int(v) for v in sorted_ids]


def finite_rows(tf: TextFile, values: np.ndarray, rows: np.ndarray, what: str) -> None:
    """Error naming the line of the first row of ``values`` (n, ...) that is not finite."""
    bad = ~np.isfinite(values.reshape(len(values), -1)).all(axis=1)
    if bad.any():
        k = int(np.argmax(bad))
        raise tf.error(int(rows[k]), f"{what}: values too large (overflow)")


def fmt17(x) -> str:
    """Shortest text that reads back to the same float64."""
    return repr(float(x))
