"""The job behind ``saa detect`` and ``saa run``: a source through the pipeline into a results
folder (:mod:`.job`; its docstring lists every column); the run's warnings (:mod:`.warnlog`);
the long-run check ``saa soak`` (:mod:`.soak`).
"""

from .job import RunSummary, check_source, run

__all__ = [
    "run",
    "check_source",
    "RunSummary",
]
