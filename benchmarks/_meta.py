"""What every benchmark's JSON records about the machine and the run (``meta``)."""

from __future__ import annotations

import os
import time


def run_meta(t0: float, **settings) -> dict:
    """Versions, CPUs, load average, the run's ``settings`` and its wall time since ``t0``
    (``time.perf_counter()``), in seconds."""
    import jax

    import ipgsim

    return {
        "ipgsim": ipgsim.__version__,
        "jax": jax.__version__,
        "cpu_count": os.cpu_count(),
        "load_avg": os.getloadavg(),
        **settings,
        "wall_s": round(time.perf_counter() - t0, 1),
    }
