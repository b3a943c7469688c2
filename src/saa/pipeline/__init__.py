"""The flight pipeline: the stages chained frame by frame (:mod:`.pipeline`), what it is built
from (:mod:`.stages`), their composed configuration (:mod:`.config`, described key by key by
:mod:`.reference`) and the look-ahead worker process (:mod:`.forked`).
"""

from .config import PipelineConfig, load_config, dump_toml
from .pipeline import STAGES, FrameResult, Pipeline
from .stages import Stages, StageTimer, build_stages

__all__ = [
    "dump_toml",
    "FrameResult",
    "load_config",
    "Pipeline",
    "PipelineConfig",
    "STAGES",
    "Stages",
    "StageTimer",
    "build_stages",
]
