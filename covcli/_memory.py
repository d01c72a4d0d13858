"""Peak memory of a stretch of code, as the operating system sees it (resident set size).

On Linux the kernel keeps the process's high-water mark (``VmHWM`` in ``/proc/self/status``) and
lets the process reset it (writing ``5`` to ``/proc/self/clear_refs``), so each pipeline stage gets
its own peak, native allocations of numpy and numba included, at no cost to the code measured.
Elsewhere the peak is ``getrusage``'s, which cannot be reset: the process's peak so far.
"""

from __future__ import annotations

import sys

_STATUS = "/proc/self/status"
_CLEAR = "/proc/self/clear_refs"


def _status_kib(field: str) -> int | None:
    try:
        with open(_STATUS) as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _can_reset() -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        with open(_CLEAR, "w") as f:
            f.write("5")
        return _status_kib("VmHWM") is not None
    except OSError:
        return False


_RESETTABLE = _can_reset()


def reset_peak() -> None:
    """Start a new measuring window (a no-op where the peak cannot be reset)."""
    if _RESETTABLE:
        try:
            with open(_CLEAR, "w") as f:
                f.write("5")
        except OSError:
            pass


def peak_bytes() -> int:
    """Peak resident set size since the last :func:`reset_peak` (or since the process started)."""
    if _RESETTABLE:
        kib = _status_kib("VmHWM")
        if kib is not None:
            return kib * 1024
    import resource

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(peak if sys.platform == "darwin" else peak * 1024)  # bytes on macOS, KiB on Linux


def available_bytes() -> int | None:
    """Memory the process could still get without swapping (Linux ``MemAvailable``, else the
    physical memory), or None when the system does not say."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    import os

    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return None


def current_bytes() -> int:
    kib = _status_kib("VmRSS")
    if kib is not None:
        return kib * 1024
    return peak_bytes()


__all__ = ["reset_peak", "peak_bytes", "current_bytes", "available_bytes"]
