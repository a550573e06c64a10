"""``urhrc detect``: the exported step over whole recordings (one jitted scan), scored against labels.

:mod:`~urhrc.detect.core` (the scan, pure), :mod:`urhrc.hrc.scoring` (episodes and metrics,
the one scoring module), :mod:`~urhrc.commands.detect` (the command); the figure is :mod:`urhrc.report.detect`.
"""
from .core import (DetectInputError, dataset_arrays, recording_rate, replay_function, resolve, run_detection,
                   split_gains)
from ..hrc.scoring import check_bars, episodes, pooled, score_events

__all__ = ["DetectInputError", "dataset_arrays", "recording_rate", "replay_function", "resolve", "run_detection",
           "split_gains", "check_bars", "episodes", "pooled", "score_events"]
