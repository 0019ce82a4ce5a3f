"""Runs and datasets on disk: a run folder (:mod:`~ipgsim.storage.run_folder`: Parquet, NPZ,
ETH/UCY, summary) and sharded, resumable datasets (:mod:`~ipgsim.storage.dataset`).
"""
