"""Provenance: the software versions and the machine recorded with results (a dataset's
manifest, a bench's JSON). Results agree to the bit only where these agree.
"""

from __future__ import annotations

import contextlib
import logging
import platform
from pathlib import Path

import numpy as np
import pyarrow as pa

from ipgsim.runtime.process import worker_env

log = logging.getLogger(__name__)


# CPU features that change how XLA:CPU vectorises, and so the rounding of every solve
_SIMD_FEATURES = ("avx512f", "avx2", "avx", "fma", "sse4_2", "asimd", "sve")


def cpu_info() -> dict[str, str]:
    """``cpu`` (model name) and ``cpu_features`` (the SIMD features of
    :data:`_SIMD_FEATURES` it has, space-separated), from ``/proc/cpuinfo`` where it exists."""
    model, feats = platform.processor(), set()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, val = line.partition(":")
            key = key.strip().lower()
            if key == "model name":
                model = val.strip()
            elif key in ("flags", "features"):
                feats |= set(val.split())
    return {
        "cpu": model or platform.machine(),
        "cpu_features": " ".join(f for f in _SIMD_FEATURES if f in feats),
    }


def versions() -> dict[str, str]:
    """Software versions and the machine, recorded with results (a dataset's manifest, a
    bench's JSON): results agree to the bit only where these do. Knife-edge cases can
    change outcome between CPUs (docs/datasets.md, "Same seed, same result; nothing
    lost")."""
    import jax
    import jaxlib

    import ipgsim

    out = {
        "python": platform.python_version(),
        "ipgsim": ipgsim.__version__,
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "numpy": np.__version__,
        "pyarrow": pa.__version__,
        "platform": platform.platform(),
        **cpu_info(),
        "xla_flags": worker_env(cache="")["XLA_FLAGS"],  # those the worker processes run with
    }
    for mod in ("dask", "distributed"):
        with contextlib.suppress(ImportError):
            out[mod] = __import__(mod).__version__
    return out
