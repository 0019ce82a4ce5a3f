"""The closed loop: :mod:`ipgsim.sim.loop` (one episode, step by step; its public names are
importable from here), :mod:`ipgsim.sim.lockstep` (many episodes stepped together),
:mod:`ipgsim.sim.outcome` (the outcome rules) and :mod:`ipgsim.sim.observation`.
"""

from ipgsim.sim.loop import (
    STEP_STATS,
    ClosedLoop,
    Episode,
    SimConfig,
    build_episode,
    external_control,
    gather_outputs,
    run,
)

__all__ = [
    "ClosedLoop",
    "Episode",
    "STEP_STATS",
    "SimConfig",
    "build_episode",
    "external_control",
    "gather_outputs",
    "run",
]
