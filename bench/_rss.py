"""Peak memory of the current process, for benchmarks that measure a child process's own peak."""

from __future__ import annotations

import resource
from pathlib import Path


def peak_mb() -> float:
    """This process's peak resident memory in MB.

    VmHWM is this process's own peak; ``ru_maxrss`` of a child started by exec can keep the
    parent's figure from before the exec, so it is only the fallback where /proc is absent.
    """
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
