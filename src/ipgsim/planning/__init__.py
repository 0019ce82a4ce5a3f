"""The planners (:mod:`~ipgsim.planning.planners`: IPG, centralized, vanilla, brake, ignore)
and the traced solver functions kept on disk (:mod:`~ipgsim.planning.tracecache`).
"""
