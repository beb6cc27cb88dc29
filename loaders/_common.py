"""Shared machinery of the readers: text files with line numbers, checked numeric blocks,
the box option, and the construction of a validated, wrapped :class:`Packing`.

Every error a reader raises on purpose is a :class:`FileFormatError` whose message starts
with ``"<file>, line <k>: "`` (or ``"<file>: "`` when no line applies).
"""

from __future__ import annotations

import gzip
import math
import os
import stat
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


class LoaderWarning(UserWarning):
    """A file that was read, but with something the user should know (e.g. a force file
    that covers only part of the contacts)."""


_BOMS = ((b"\xef\xbb\xbf", "utf-8"), (b"\xff\xfe", "utf-16-le"), (b"\xfe\xff", "utf-16-be"))


#: Memory a reader needs per byte of text, at the least (lines, tokens, arrays: about 10
#: measured): a file whose text needs more than is available is refused before it is read.
TEXT_MEMORY_FACTOR = 4
_CHUNK = 64 << 20


def _require_text_memory(path: Path, nbytes: int) -> None:
    from quasistatic.resources import require_memory
    require_memory(TEXT_MEMORY_FACTOR * nbytes, f"reading {path} ({nbytes / 2**20:.4g} MiB of text)",
                   "split the file (one frame per file) or read it on a machine with more memory")


def _read_all(path: Path, fh) -> bytes:
    """The rest of ``fh`` in chunks, the memory checked as they come (a pipe or a gzip stream
    does not tell its size in advance)."""
    parts, total = [], 0
    while chunk := fh.read(_CHUNK):
        parts.append(chunk)
        total += len(chunk)
        _require_text_memory(path, total)
    return b"".join(parts)


def read_bytes(path, limit: int | None = None) -> bytes:
    """The bytes of ``path``, gzip-compressed or not (at most ``limit`` of the content).

    The one opener of every text reader (and of format detection): a missing file, a
    directory or corrupt gzip data is a FileFormatError naming the file; a whole file whose
    text would not fit in memory (a huge file, a gzip bomb, an endless pipe) a ResourceError,
    before it does.
    """
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            regular = stat.S_ISREG(os.fstat(fh.fileno()).st_mode)
            if limit is None and regular:
                _require_text_memory(path, os.fstat(fh.fileno()).st_size)
            data = fh.read(2 if limit is None else limit)
            gz = data[:2] == b"\x1f\x8b"
            if limit is None and not gz:
                data += fh.read() if regular else _read_all(path, fh)
    except FileNotFoundError:
        raise FileFormatError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise FileFormatError(f"{path}: is a directory, not a file") from None
    if gz:
        if not regular:
            raise FileFormatError(f"{path}: gzip data from a pipe: decompress it first, or give the .gz file")
        try:
            with gzip.open(path, "rb") as fh:
                data = fh.read(limit) if limit is not None else _read_all(path, fh)
        except (OSError, EOFError, zlib.error) as exc:
            raise FileFormatError(f"{path}: corrupt gzip data ({exc})") from None
    return data


def text_encoding(data: bytes) -> tuple[str, int]:
    """(codec, length of the byte-order mark) of ``data``: a UTF-8 BOM (as Windows editors
    write) or a UTF-16 one (PowerShell's ``>``) is honoured and dropped; else UTF-8."""
    for bom, codec in _BOMS:
        if data.startswith(bom):
            return codec, len(bom)
    return "utf-8", 0


def decode_head(data: bytes) -> str:
    """The first bytes of a file as text, for format sniffing (byte-order mark dropped)."""
    codec, skip = text_encoding(data)
    return data[skip:].decode(codec, errors="replace")


class TextFile:
    """The lines of a (possibly gzip-compressed) text file, kept with their numbers.

    ``lines[k]`` is line ``k + 1`` of the file, without its end-of-line characters.
    A byte-order mark is dropped (UTF-8, or UTF-16 text).  Binary content (NUL bytes,
    invalid UTF-8) raises FileFormatError naming the line.  ``final_newline`` says whether
    the file ends with an end-of-line (see :meth:`require_final_newline`).
    """

    def __init__(self, path):
        self.path = Path(path)
        data = read_bytes(self.path)
        codec, skip = text_encoding(data)
        data = data[skip:]
        if codec == "utf-8":
            nul = data.find(b"\x00")
            if nul >= 0:
                raise self.error(data.count(b"\n", 0, nul) + 1, "binary data (NUL byte): not a text file, or corrupt")
        try:
            text = data.decode(codec)
        except UnicodeDecodeError as exc:
            line = data.count(b"\n", 0, exc.start) + 1
            raise self.error(line, f"binary data (byte 0x{data[exc.start]:02x}): not a text file, or corrupt") from None
        if codec != "utf-8" and "\x00" in text:
            raise self.error(text.count("\n", 0, text.index("\x00")) + 1, "binary data (NUL character): corrupt")
        self.final_newline = text.endswith("\n") or not text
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

    def number(self, index: int, what: str, kind=float, count: int | None = None, exact: bool = False):
        """The number(s) on line ``index``: ``count`` of them (None: one, returned bare);
        with ``exact``, more tokens on the line are an error too (a field not read is a
        field misread)."""
        toks = self.need(index, what).split()
        n = 1 if count is None else count
        if len(toks) < n or (exact and len(toks) > n):
            raise self.error(index + 1, f"expected {n} number(s) for {what}, found {len(toks)}")
        vals = [self.parse(t, index, what, kind) for t in toks[:n]]
        return vals[0] if count is None else vals

    def require_final_newline(self, program: str) -> None:
        """Error if the file does not end with an end-of-line.

        ``program`` (LAMMPS) ends every line it writes with one, so a file without it was cut
        short, possibly in the middle of its last number, which would otherwise be read with
        the digits it kept.
        """
        if not self.final_newline:
            raise self.error(len(self.lines), f"the file does not end with an end-of-line, as every file {program} "
                                              f"writes does: it was cut short, maybe in the middle of the number "
                                              f"{(self.lines[-1].split() or [''])[-1][:40]!r} (file truncated?)")

    def check_last_field(self, data_lines, sep: str | None = None, comment: str | None = None) -> None:
        """Error if the file, without a final end-of-line, ends in a number shorter than
        every number of its column in the rows above (a file cut in the middle of it).

        For formats whose writers do not all end the file with an end-of-line: the widths
        are compared (up to 200 rows above, at least 2); a column of variable width cannot
        reveal a cut and passes.  ``data_lines``: 0-based indices of the numeric rows.
        """
        if self.final_newline or len(data_lines) < 3 or data_lines[-1] != len(self.lines) - 1:
            return

        def tokens(k):
            ln = self.lines[k].split(comment, 1)[0] if comment else self.lines[k]
            return [t.strip() for t in ln.split(sep)] if sep else ln.split()

        last = tokens(data_lines[-1])
        if not last:
            return
        col = len(last) - 1
        above = [tokens(k) for k in data_lines[-201:-1]]
        widths = [len(r[col]) for r in above if len(r) == len(last)]
        if len(widths) >= 2 and len(last[col]) < min(widths):
            raise self.error(len(self.lines), f"the file ends without an end-of-line in {last[col]!r}, shorter than "
                                              f"every value of its column above ({min(widths)} characters or more): "
                                              "cut short in the middle of a number? (if the file is whole, end it "
                                              "with a newline)")

    def parse(self, token: str, index: int, what: str, kind=float):
        token = str(token)  # numpy strings would print as np.str_('...')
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
                        raise self.error(start + r + 1, f"column {names[c]}: {str(tok)!r} is not a number") from None
            vals = np.array([[float(t) for t in row] for row in tokens], dtype=float).reshape(tokens.shape)
        bad = ~np.isfinite(vals)
        if bad.any():
            r, c = np.argwhere(bad)[0]
            raise self.error(start + int(r) + 1, f"column {names[c]}: non-finite value {str(tokens[r, c])!r}")
        return vals

    def integers(self, values: np.ndarray, start: int, name: str) -> np.ndarray:
        """int64 array from float ``values`` (n,), which must be whole numbers."""
        bad = (values != np.round(values)) | (np.abs(values) > 2.0**53)
        if bad.any():
            r = int(np.argmax(bad))
            raise self.error(start + r + 1, f"column {name}: {float(values[r])!r} is not an integer")
        return values.astype(np.int64)


def check_unique_ids(tf: TextFile, ids: np.ndarray, start: int | None = None, what: str = "atom id",
                     rows: np.ndarray | None = None, minimum: int | None = None) -> None:
    """Error naming both lines if an id appears twice, or the line of an id below ``minimum``.

    The rows are consecutive lines from 0-based ``start``, or at the 1-based lines ``rows``.
    """
    rows = np.arange(start + 1, start + 1 + len(ids)) if rows is None else np.asarray(rows)
    if minimum is not None and len(ids) and ids.min() < minimum:
        k = int(np.argmin(ids))
        raise tf.error(int(rows[k]), f"{what} {int(ids[k])}: ids start at {minimum}")
    order = np.argsort(ids, kind="stable")
    dup = np.nonzero(np.diff(ids[order]) == 0)[0]
    if dup.size:
        # the first repeat in file order
        second = order[dup + 1]
        b = int(second[np.argmin(rows[second])])
        a = int(np.nonzero(ids == ids[b])[0][0])
        raise tf.error(int(rows[b]), f"{what} {int(ids[a])} appears twice (lines {rows[a]} and {rows[b]})")


def pair_keys(i: np.ndarray, j: np.ndarray, image: np.ndarray) -> np.ndarray:
    """(n, 5) int64 rows (min(i, j), max(i, j), image seen from the smaller index): the same
    contact listed as (i, j, k) or (j, i, -k) gets the same row."""
    flip = (i > j) | ((i == j) & (image[:, 0] * 9 + image[:, 1] * 3 + image[:, 2] < 0))
    a, b = np.where(flip, j, i), np.where(flip, i, j)
    return np.column_stack([a, b, np.where(flip[:, None], -image, image)]).astype(np.int64)


def check_unique_pairs(tf: TextFile, i, j, image, ids1, ids2, rows) -> None:
    """Error naming the file, both lines and the pair if a contact is listed twice (in either
    order): the reader would otherwise keep one of the two forces."""
    if len(i) < 2:
        return
    keys = pair_keys(np.asarray(i), np.asarray(j), np.asarray(image))
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    repeated = np.nonzero(counts[inverse] > 1)[0]
    if repeated.size:
        # the first line that repeats an earlier one, in file order
        seen = {}
        for k in repeated[np.argsort(np.asarray(rows)[repeated], kind="stable")]:
            if inverse[k] in seen:
                a = seen[inverse[k]]
                raise tf.error(int(rows[k]), f"pair {int(ids1[a])}-{int(ids2[a])} listed twice (lines {rows[a]} and "
                                             f"{rows[k]}): duplicate contacts in the force file (newton off, or files "
                                             "concatenated?)")
            seen[inverse[k]] = k


#: A force file must give the force of at least this fraction of the packing's geometric
#: contacts (overlapping pairs); below it the file is refused, above it each missing one
#: is a LoaderWarning (a dump of the same step may miss the odd contact that formed
#: between the neighbour list and the dump; the missing ones get the law's normal force
#: and no tangential force).
MIN_FORCE_COVERAGE = 0.95


def check_coverage(tf: TextFile, packing: Packing, cf: ContactForces) -> None:
    """Compare the pairs of a force file with the packing's geometric contacts.

    FileFormatError below :data:`MIN_FORCE_COVERAGE`, a :class:`LoaderWarning` with the
    counts when some contacts are missing; a packing whose overlaps the analysis refuses
    anyway is not checked here (that error comes with the analysis).
    """
    import warnings

    from quasistatic.contacts import find_contacts
    bare = replace(packing, contact_forces=None)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            geo = find_contacts(bare, use_carried_forces=False)
    except InputError:
        return
    n_geo = len(geo)
    if n_geo == 0:
        return
    have = {tuple(r) for r in pair_keys(cf.i, cf.j, cf.image).tolist()}
    missing = sum(1 for r in pair_keys(geo.i, geo.j, geo.image).tolist() if tuple(r) not in have)
    if not missing:
        return
    covered = n_geo - missing
    what = (f"the file gives forces for {covered} of the {n_geo} contacts (overlapping pairs) of the packing "
            f"({missing} missing, {len(cf)} pairs in the file)")
    if covered < MIN_FORCE_COVERAGE * n_geo:
        raise tf.error(None, f"{what}: below {MIN_FORCE_COVERAGE:.0%}, a partial file (cut, filtered, of another "
                             "step or of part of the grains?)")
    warnings.warn(f"{tf.path}: {what}; the missing ones get the law's normal force and no tangential force",
                  LoaderWarning, stacklevel=4)


def file_units(tf: TextFile, name, line: int | None, option=None):
    """The unit system ``option`` if given, else the one the file names at 1-based ``line``
    (an unknown name there is a FileFormatError naming that line)."""
    from .units import get_units
    if option is not None and name is not None and str(option).lower() != str(name).lower():
        raise tf.error(line, f"the file says units {name!r} but units={option!r} was given")
    if option is not None or name is None:
        return get_units(option)
    try:
        return get_units(name)
    except InputError as exc:
        raise tf.error(line, str(exc)) from None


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


def box_option(tf: TextFile, box, file_matrix, file_line: int | None):
    """(cell matrix, 1-based line or None) of a file whose cell the ``box=`` option may give.

    The option wins (docs/loaders.md); when the file has a cell too and the two differ, a
    :class:`LoaderWarning` says so, naming the line, rather than the file's cell being
    dropped unsaid.  Without the option: the file's cell (None if it has none).
    """
    if box is None:
        return file_matrix, file_line
    h = parse_box(box).matrix
    if file_matrix is not None and not np.allclose(h, file_matrix, rtol=1e-9, atol=0):
        import warnings
        warnings.warn(f"{tf.path}: the box= option {h.T.ravel().tolist()} replaces the different cell "
                      f"{np.asarray(file_matrix).T.ravel().tolist()} of line {file_line}", LoaderWarning, stacklevel=4)
    return h, None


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
                  contact_forces: ContactForces | None = None, box_from: str | None = None) -> Packing:
    """Validated Packing with positions (N, 3) m wrapped into the cell.

    ``rows`` (N,) are the 1-based file lines of the grains, ``box_line`` that of the box, both
    for error messages (``box_from``: where the box came from, when not a line or the box=
    option).  Unless ``unwrapped``, a grain more than one cell outside the box is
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
        raise tf.error(int(rows[k]), f"radius must be positive, got {float(radii[k])!r}")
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
        raise tf.error(int(rows[k]), f"radius {float(radii[k])!r} absurdly large for the cell")
    s = box.fractional(positions)
    huge = ~np.all(np.abs(s) < 1e9, axis=1)
    if huge.any():
        k = int(np.argmax(huge))
        raise tf.error(int(rows[k]), f"grain at fractional coordinates {s[k].tolist()}: absurdly far from the cell")
    if not unwrapped:
        far = np.any((s < -FAR) | (s >= 1.0 + FAR), axis=1)
        if far.any():
            k = int(np.argmax(far))
            given = box_from or (f"given at line {box_line}" if box_line else "given as the box= option (--box)")
            raise tf.error(
                int(rows[k]),
                f"grain at fractional coordinates {np.round(s[k], 3).tolist()} lies more than one cell "
                f"outside the box {given}: wrong box, wrong units, or unwrapped coordinates",
            )
    shift = np.floor(s)
    s = s - shift
    s[s >= 1.0] = 0.0
    pos = box.cartesian(s)
    _check_coincident(tf, pos, rows)
    if contact_forces is not None and len(contact_forces):
        sh = shift.astype(np.int64)
        contact_forces = replace(contact_forces, image=contact_forces.image + sh[contact_forces.j] - sh[contact_forces.i])
    try:
        return Packing(pos, radii, box, material, metadata, contact_forces)
    except InputError as exc:
        raise tf.error(box_line, str(exc)) from None


#: Positions printed coarser than this fraction of the mean overlap are warned about: the
#: overlaps (h/d ~ 1e-4) and with them the contacts and forces are lost in the rounding.
COARSE_RESOLUTION = 1e-2
_RESOLUTION_SAMPLE = 3000


def text_resolution(tokens) -> float:
    """Resolution of printed decimal numbers (array of str, file units): the median over (at
    most the first 3000 of) them of the place value of the last printed digit, e.g. 1e-8 for
    '0.00123457' or '1.23457e-03'.  The median, because an exact value printed short ('0.5',
    by a shortest round-trip writer) says nothing of the file's precision."""
    res = []
    for t in np.asarray(tokens, dtype=str).ravel()[:_RESOLUTION_SAMPLE]:
        mant, _, exp = t.lower().partition("e")
        try:
            e = int(exp) if exp else 0
        except ValueError:
            continue
        dot = mant.find(".")
        res.append(10.0 ** (e - (len(mant) - dot - 1 if dot >= 0 else 0)))
    return float(np.median(res)) if res else 0.0


def warn_coarse_positions(tf: TextFile, packing: Packing, resolution: float) -> None:
    """A :class:`LoaderWarning` naming the file when the positions' ``resolution`` (m) is
    above COARSE_RESOLUTION × the mean overlap of the packing's touching pairs."""
    from quasistatic.contacts import find_contacts

    if not resolution > 0:
        return
    try:
        overlap = find_contacts(packing, use_carried_forces=False, max_overlap=np.inf).overlap
    except InputError:  # an absurd packing: the analysis will say why
        return
    if len(overlap) and resolution > COARSE_RESOLUTION * float(overlap.mean()):
        import warnings
        warnings.warn(f"{tf.path}: positions are printed to {resolution:.3g} m, not small against the mean overlap "
                      f"of the touching grains ({float(overlap.mean()):.3g} m): contacts and forces are lost in the "
                      "rounding; write the file at full precision (LAMMPS: dump_modify format float %.17g)",
                      LoaderWarning, stacklevel=4)


def _check_coincident(tf: TextFile, positions: np.ndarray, rows: np.ndarray) -> None:
    """Error naming both lines if two grains sit at exactly the same (wrapped) place: a
    duplicated line, which the analysis would otherwise meet as a full overlap."""
    _, first, inverse = np.unique(positions, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    dup = np.nonzero(first[inverse] != np.arange(len(positions)))[0]
    if dup.size:
        b = int(dup[np.argmin(rows[dup])])
        a = int(first[inverse[b]])
        lo, hi = sorted((int(rows[a]), int(rows[b])))
        raise tf.error(hi, f"two grains at the same place {positions[b].tolist()} (lines {lo} and {hi}): a duplicated "
                           "line?")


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
    if len(values) == 0:  # no rows (e.g. the contacts of a packing without contacts): nothing to check
        return
    bad = ~np.isfinite(values.reshape(len(values), -1)).all(axis=1)
    if bad.any():
        k = int(np.argmax(bad))
        raise tf.error(int(rows[k]), f"{what}: values too large (overflow)")


def fmt17(x) -> str:
    """Shortest text that reads back to the same float64."""
    return repr(float(x))
