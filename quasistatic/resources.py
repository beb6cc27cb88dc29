"""Bounds on resources: estimate a big allocation before making it, refuse it with the numbers.

A computation that would exhaust the machine's memory must fail at once with a typed error
(:class:`quasistatic.errors.ResourceError`: the estimate and what is available), not after
minutes of swapping, by the kernel's OOM killer or with a MemoryError from deep inside
numpy.  Callers estimate the bytes of their largest allocation (a lower-side estimate: a
refusal must be certain to be right) and call :func:`require_memory` before making it.
"""

from __future__ import annotations

import os

from .errors import ResourceError

#: grains beyond which a generated packing (lattice, MD gas) is refused outright, whatever
#: the memory: far beyond anything the analysis or the MD of this toolkit can process
MAX_GRAINS = 10**8


def format_bytes(n: float) -> str:
    """``n`` bytes in binary units, e.g. ``7.45 GiB``."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024.0 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.3g} {unit}"
        n /= 1024.0
    return f"{n:.3g} PiB"  # pragma: no cover


def _meminfo_available() -> int | None:
    """MemAvailable of /proc/meminfo (bytes): memory that can be allocated without swapping."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:  # other Unixes: free physical pages
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def _cgroup_headroom() -> int | None:
    """memory.max − memory.current of this process's cgroup (v2), when it has a limit."""
    try:
        with open("/sys/fs/cgroup/memory.max") as f:
            limit = f.read().strip()
        if limit == "max":
            return None
        with open("/sys/fs/cgroup/memory.current") as f:
            return max(0, int(limit) - int(f.read().strip()))
    except (OSError, ValueError):
        return None


def _address_space_headroom() -> int | None:
    """RLIMIT_AS (ulimit -v) minus the address space already mapped, when a limit is set."""
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
        if soft == resource.RLIM_INFINITY:
            return None
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmSize:"):
                    return max(0, soft - int(line.split()[1]) * 1024)
        return soft
    except (ImportError, OSError, ValueError):
        return None


def available_memory() -> int | None:
    """Bytes this process can still allocate: the least of MemAvailable, the headroom of a
    cgroup memory limit and that of an address-space limit; None when none is known."""
    known = [v for v in (_meminfo_available(), _cgroup_headroom(), _address_space_headroom()) if v is not None]
    return min(known) if known else None


def require_memory(nbytes: float, what: str, hint: str = "") -> None:
    """Raise ResourceError if ``what`` (e.g. "the Cholesky factor of a 6000-unknown matrix"),
    estimated at ``nbytes``, needs more memory than is available.  ``hint``: what to do
    instead, appended to the message.  Does nothing when the available memory is unknown."""
    available = available_memory()
    if available is None or nbytes <= available:
        return
    raise ResourceError(
        f"{what} needs about {format_bytes(nbytes)} of memory, more than the {format_bytes(available)} "
        f"available{'; ' + hint if hint else ''}",
        needed=int(min(nbytes, 2**62)), available=available,
    )
