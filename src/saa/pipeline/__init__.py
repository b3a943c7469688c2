"""The flight pipeline: the stages chained frame by frame (:mod:`.pipeline`), their composed
configuration (:mod:`.config`) and the look-ahead worker process (:mod:`.forked`).
"""

from .config import PipelineConfig, load_config, dump_toml
from .pipeline import STAGES, FrameResult, Pipeline

__all__ = [
    "dump_toml",
    "FrameResult",
    "load_config",
    "Pipeline",
    "PipelineConfig",
    "STAGES",
]
