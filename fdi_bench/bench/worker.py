"""What a worker does with one task: the task's work, timed by part.

The executors (:mod:`fdi_bench.scale.executors`) are handed :func:`run_task` by the
harness; they know how to run a function over tasks, not what a task is. The work of
whole runs is :mod:`fdi_bench.bench.tasks`'; that of long healthy flights, streamed in
pieces, :mod:`fdi_bench.bench.healthy`'s, which builds on it.
"""

from __future__ import annotations

from fdi_bench.bench import healthy, tasks
from fdi_bench.bench.tasks import (
    CalibrationRunsTask,
    CalibrationTask,
    EvaluationTask,
    FitTask,
    ShowingTask,
)

__all__ = ["run_task"]


def _work(task):
    if isinstance(task, CalibrationTask):
        return tasks.run_calibration
    if isinstance(task, FitTask):
        return tasks.run_fit
    if isinstance(task, CalibrationRunsTask):
        return tasks.run_calibration_and_fit
    if isinstance(task, ShowingTask):
        return healthy.show_flights
    if isinstance(task, EvaluationTask) and task.duration is not None:
        return healthy.evaluate_streamed
    return tasks.run_evaluation


def run_task(task) -> dict:
    """Execute a task; the picklable entry point for process pools and Dask. The result
    carries the task's CPU seconds, where it ran and its wall time per part
    (:func:`fdi_bench.bench.tasks.timed`)."""
    return tasks.timed(_work(task), task)
