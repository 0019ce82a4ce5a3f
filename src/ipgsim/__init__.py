"""ipgsim: multi-agent navigation interactions generated with Imagined Potential Games.

Importing the package switches JAX to float64 (at once if JAX is already imported, else through
``JAX_ENABLE_X64`` when it is): the iLQR games converge to far worse optima in float32
(docs/model.md, "Solver"), so double precision is part of the method.
"""

import os
import sys

if "jax" in sys.modules:  # JAX came first: switch it now
    sys.modules["jax"].config.update("jax_enable_x64", True)
else:  # JAX reads this when it is imported, so a command that needs no JAX never imports it
    os.environ["JAX_ENABLE_X64"] = "true"

__version__ = "0.1.0"


def setup(cache: str | None = None) -> None:
    """Give this process the CLI's settings; call it first, before any JAX computation.

    The same as :func:`ipgsim.runtime.process.worker_setup`: one thread in XLA's CPU pool, the
    solver's small loops compiled whole, XLA's elemental fusion emitters on jaxlib 0.10, and
    the persistent compilation cache (``cache``; default ``IPGSIM_CACHE`` or
    ``~/.cache/ipgsim/jax``). Without it a script runs slower (measured in
    docs/getting-started.md, "Use"), compiles anew in every process, and rounds differently
    from the CLI in the last bits, which can move an outcome that is a knife edge.
    Idempotent; called after JAX has started, it warns that the XLA settings need a new
    process."""
    from ipgsim.runtime.process import worker_setup

    worker_setup(cache)
