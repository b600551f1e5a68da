"""ORB-SLAM3 in the loop (extra ``slam``): vocabularies, worker subprocesses, stream runs and evaluation.

Nothing here imports ``pyorbslam3`` or ``evo`` at import time; the worker process and the evaluation
import them when they run and raise :class:`~mucaslam.core.errors.MissingExtraError` when they are missing.
"""
