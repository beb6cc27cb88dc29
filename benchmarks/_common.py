"""Helpers shared by the benchmark scripts: memory probes of this process and the CPU model (Linux /proc).

The scripts put their own folder on ``sys.path`` so that ``import _common`` works whether they are
run from the repository root, from inside benchmarks/, or loaded by path (tests).
"""

from __future__ import annotations


def status_bytes(key: str) -> int:
    """A memory field of /proc/self/status (``VmRSS``, ``VmHWM`` …) in bytes; 0 where absent."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
    return 0


def reset_peak() -> bool:
    """Reset the peak resident memory (VmHWM) to the current one by writing 5 to
    /proc/self/clear_refs, so that a later VmHWM is the peak of what follows (native
    allocations included).  False where the kernel does not allow it."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo; "unknown" where there is none."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"
