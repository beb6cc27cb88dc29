"""Progress on stderr: bars with an ETA, one-line notes, the MD compilation notice.

The only importer of tqdm (extra ``progress``); without it a plain bar of the same
information is drawn.  A bar shows only on a terminal: when its stream is not a TTY (a log
file, a pipe, a notebook's captured stderr) or with ``quiet`` it draws nothing, so that
logs hold only the lines that a program meant to write.  A note (a protocol change during
a run, a stage being skipped) is printed whatever the stream, unless ``quiet``: it belongs
in a log too.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

__all__ = ["Bar", "bar", "interactive", "note", "compile_notice", "kernels_cached"]


def interactive(stream=None, quiet: bool = False) -> bool:
    """Whether a bar would be drawn on ``stream`` (default stderr): a terminal, not ``quiet``."""
    stream = sys.stderr if stream is None else stream
    if quiet:
        return False
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


def _tqdm():
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm


class Bar:
    """A progress bar of ``total`` units (a count, or a float such as a strain); a no-op when
    not :func:`interactive`.  Use as a context manager, or call :meth:`close`."""

    def __init__(self, total: float, desc: str = "", *, unit: str = "it", stream=None, quiet: bool = False):
        self.stream = sys.stderr if stream is None else stream
        self.total = total
        self.desc = desc
        self.unit = unit
        self.n = 0
        self._counted = float(total).is_integer()
        self.enabled = interactive(self.stream, quiet)
        self._tq = None
        self._t0 = time.monotonic()
        self._drawn = -1.0
        if self.enabled:
            tqdm = _tqdm()
            if tqdm is not None:
                fmt = None if self._counted else \
                    "{desc}: {percentage:3.0f}%|{bar}| {n:.3g}/{total:.3g} {unit} [{elapsed}<{remaining}]"
                self._tq = tqdm(total=total, desc=desc, unit=unit, file=self.stream, leave=True, dynamic_ncols=True,
                                bar_format=fmt)
            else:
                self._draw(force=True)

    def update(self, n: float = 1) -> None:
        """Advance by ``n`` units."""
        self.set(self.n + n)

    def set(self, value: float) -> None:
        """Move to ``value`` units done (clipped to [current, total]: a bar never goes back;
        NaN leaves it where it is)."""
        value = float(value)
        if value != value:  # NaN: not measured yet (a strain before its reference cell is set)
            return
        value = min(max(value, self.n), float(self.total))
        if self._counted and value.is_integer():
            value = int(value)  # a count shows as 3/4, not 3.0/4
        delta, self.n = value - self.n, value
        if not self.enabled or delta <= 0:
            return
        if self._tq is not None:
            self._tq.update(delta)
        else:
            self._draw()

    def describe(self, desc: str) -> None:
        """Name what is being done now (a stage, a phase)."""
        self.desc = desc
        if self._tq is not None:
            self._tq.set_description_str(desc, refresh=True)
        elif self.enabled:
            self._draw(force=True)

    def write(self, line: str) -> None:
        """One line above the bar (the bar is drawn again below it)."""
        if self._tq is not None:
            self._tq.write(line, file=self.stream)
        else:
            if self.enabled:
                self.stream.write("\n")
            self.stream.write(line + "\n")
            self.stream.flush()

    def _draw(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._drawn < 0.5:
            return
        self._drawn = now
        frac = self.n / self.total if self.total else 1.0
        elapsed = now - self._t0
        eta = f", ETA {elapsed * (1 - frac) / frac:.0f} s" if 0 < frac < 1 else ""
        self.stream.write(f"\r{self.desc}: {100 * frac:3.0f}% ({self.n:g}/{self.total:g} {self.unit}, "
                          f"{elapsed:.0f} s{eta})")
        self.stream.flush()

    def close(self) -> None:
        if not self.enabled:
            return
        if self._tq is not None:
            self._tq.close()
        else:
            self._draw(force=True)
            self.stream.write("\n")
            self.stream.flush()
        self.enabled = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def bar(total: float, desc: str = "", *, unit: str = "it", stream=None, quiet: bool = False) -> Bar:
    """A :class:`Bar` of ``total`` ``unit`` on ``stream`` (default stderr)."""
    return Bar(total, desc, unit=unit, stream=stream, quiet=quiet)


def note(message: str, *, stream=None, quiet: bool = False) -> None:
    """One line on ``stream`` (default stderr) unless ``quiet``; above any tqdm bar drawn."""
    if quiet:
        return
    stream = sys.stderr if stream is None else stream
    tqdm = _tqdm() if interactive(stream) else None
    if tqdm is not None:
        tqdm.write(message, file=stream)
    else:
        stream.write(message + "\n")
        stream.flush()


#: the numba kernel modules of quasistatic.md, each cached in md/__pycache__ (cache=True)
KERNEL_MODULES = ("neighbours", "forces", "integrate", "random_fill")

_told_compile = False


def _cache_folders(folder) -> list[Path]:
    if folder is not None:
        return [Path(folder)]
    here = Path(__file__).resolve().parent / "md" / "__pycache__"
    env = os.environ.get("NUMBA_CACHE_DIR")  # numba then caches under this folder instead
    return [here] + ([Path(env)] if env else [])


def kernels_cached(folder=None) -> bool:
    """Whether numba's cache holds every MD kernel module (an index file ``<module>.*.nbi``
    in ``folder``, default quasistatic/md/__pycache__ and $NUMBA_CACHE_DIR): if not, the first
    MD run of this installation compiles the kernels (about 20 s)."""
    folders = [f for f in _cache_folders(folder) if f.is_dir()]
    return all(any(next(f.rglob(f"{m}.*.nbi"), None) is not None for f in folders) for m in KERNEL_MODULES)


def compile_notice(*, stream=None, quiet: bool = False, folder=None) -> bool:
    """Say, once per process and on a terminal only, that the MD kernels are being compiled
    when numba's cache is cold (:func:`kernels_cached`).  Returns whether it was said."""
    global _told_compile
    if _told_compile or not interactive(stream, quiet) or kernels_cached(folder):
        return False
    _told_compile = True
    note("compiling the MD kernels, about 20 s, once", stream=stream)
    return True
