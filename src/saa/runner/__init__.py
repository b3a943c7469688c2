"""The job behind ``saa detect`` and ``saa run``: a source through the pipeline into a results
folder (:mod:`.job`; its docstring lists every column).
"""

from .job import RunSummary, run

__all__ = [
    "run",
    "RunSummary",
]
