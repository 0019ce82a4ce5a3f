"""The model's pure pieces: the unicycle (:mod:`~ipgsim.core.dynamics`), the world's geometry
(:mod:`~ipgsim.core.world`), agents' parameters and pair rules (:mod:`~ipgsim.core.agents`),
the paper's cost terms (:mod:`~ipgsim.core.costs`) and who sees whom
(:mod:`~ipgsim.core.perception`).
"""
