"""An agent's observation vector, as the environments (:mod:`ipgsim.env`) and policies
(:mod:`ipgsim.analysis.experiments`) see it: its own state and goal, then for each other agent
its state and a 1 where it is seen, zeros where it is not.
"""

from __future__ import annotations

import numpy as np


def observation(x: np.ndarray, goals: np.ndarray, seen: np.ndarray, i: int) -> np.ndarray:
    """Agent ``i``'s observation ``(8 + 5 (N-1),)`` from the joint state ``x (N, 4)``, the
    goals ``(N, 4)`` and ``seen (N,)`` (whom agent ``i`` sees); see the module docstring."""
    others = [j for j in range(len(x)) if j != i]
    rows = [np.concatenate([x[j], [1.0]]) if seen[j] else np.zeros(5) for j in others]
    return np.concatenate([x[i], goals[i], *rows]).astype(np.float32)
