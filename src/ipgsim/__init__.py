"""ipgsim: multi-agent navigation interactions generated with Imagined Potential Games.

Importing the package switches JAX to float64: the iLQR games converge to far worse optima in
float32 (README, "The model, and the choices we made"), so double precision is part of the method.
"""

import jax

jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"
