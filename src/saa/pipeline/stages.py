"""What a :class:`~saa.pipeline.pipeline.Pipeline` is built from, and its per-stage clock.

:class:`Stages` holds replacement stages, one per role (the protocols of each stage
package's ``base.py``); a role left None is built from the
:class:`~saa.pipeline.config.PipelineConfig` by :func:`build_stages`, as Stone Soup's
tracker is built from the initiator, deleter, associator and updater it is given.
:class:`StageTimer` records the milliseconds each stage takes on one frame.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields
from types import TracebackType
from typing import Any

from ..assess.assessor import Assessor
from ..assess.base import AssessorProtocol
from ..avoid.avoider import Avoider
from ..avoid.base import AvoiderProtocol
from ..core.camera import Camera
from ..detect.base import DETECTORS, DetectorProtocol
from ..enhance.base import EnhancerProtocol
from ..enhance.conditioning import ConditionedEnhancer
from ..enhance.enhancer import Enhancer
from ..enhance.skymask import SkyMasker
from ..stabilise import Stabiliser, StabiliserProtocol
from ..tbd.base import TemporalFilter
from ..track import Tracker, TrackerProtocol
from .config import PipelineConfig

__all__ = ["StageTimer", "Stages", "build_stages"]


@dataclass(frozen=True)
class Stages:
    """Stages for a :class:`~saa.pipeline.pipeline.Pipeline`; None: built from the config.

    Attributes
    ----------
    stabiliser : StabiliserProtocol or None
        Default :class:`saa.stabilise.Stabiliser` (``cfg.stabilise``).
    skymasker : SkyMasker or None
        Default :class:`saa.enhance.skymask.SkyMasker` (``cfg.skymask``).
    enhancer : EnhancerProtocol or None
        Default :class:`saa.enhance.enhancer.Enhancer` (``cfg.enhance``), or
        :class:`saa.enhance.conditioning.ConditionedEnhancer` with ``cfg.video_conditioning``.
    filter : TemporalFilter or None
        Default: the filter ``cfg.tbd.filter`` names, built on the first frame
        (:func:`saa.tbd.make_filter`). A given one must be built for the camera's shape.
    detector : DetectorProtocol or None
        Default: the detector ``cfg.detect.detector`` names (:data:`saa.detect.base.DETECTORS`).
    tracker, assessor, avoider : TrackerProtocol, AssessorProtocol, AvoiderProtocol or None
        Defaults :class:`saa.track.Tracker`, :class:`saa.assess.Assessor`,
        :class:`saa.avoid.Avoider`; used only when ``cfg.track_enabled`` (the avoider also
        ``cfg.avoid_enabled``).

    Examples
    --------
    >>> from saa.stabilise import StabiliseConfig
    >>> cam = Camera.from_hfov(51.0, 64, 48)
    >>> s = build_stages(PipelineConfig(), cam, stages=Stages(
    ...     stabiliser=Stabiliser(StabiliseConfig(method="none"), cam)))
    >>> s.stabiliser.config.method, type(s.enhancer).__name__
    ('none', 'Enhancer')
    """

    stabiliser: StabiliserProtocol | None = None
    skymasker: SkyMasker | None = None
    enhancer: EnhancerProtocol | None = None
    filter: TemporalFilter | None = None
    detector: DetectorProtocol | None = None
    tracker: TrackerProtocol | None = None
    assessor: AssessorProtocol | None = None
    avoider: AvoiderProtocol | None = None

    def __post_init__(self) -> None:
        roles = {"stabiliser": StabiliserProtocol, "enhancer": EnhancerProtocol,
                 "filter": TemporalFilter, "detector": DetectorProtocol, "tracker": TrackerProtocol,
                 "assessor": AssessorProtocol, "avoider": AvoiderProtocol, "skymasker": SkyMasker}
        for f in fields(self):
            stage = getattr(self, f.name)
            if stage is not None and not isinstance(stage, roles[f.name]):
                raise TypeError(f"Stages.{f.name}: {type(stage).__name__} is not a "
                                f"{roles[f.name].__name__} (step, reset and its attributes)")


def build_stages(cfg: PipelineConfig, camera: Camera, state: Any | None = None, *,
                 stages: Stages | None = None) -> Stages:
    """``stages`` with every role left None built from ``cfg`` (see :class:`Stages`); the
    tracker, assessor and avoider stay None where the config switches them off, and the
    filter stays None until the first frame gives its shape."""
    s = stages or Stages()

    def pick(given: Any, make: Any) -> Any:
        return given if given is not None else make()

    on, avoid_on = cfg.track_enabled, cfg.track_enabled and cfg.avoid_enabled
    return Stages(
        stabiliser=pick(s.stabiliser, lambda: Stabiliser(cfg.stabilise, camera, state=state)),
        skymasker=pick(s.skymasker, lambda: SkyMasker(cfg.skymask)),
        enhancer=pick(s.enhancer, lambda: (ConditionedEnhancer(cfg.enhance, cfg.artefacts)
                                           if cfg.video_conditioning else Enhancer(cfg.enhance))),
        filter=s.filter,
        detector=pick(s.detector, lambda: DETECTORS.load(cfg.detect.detector)(cfg.detect, filter=cfg.tbd.filter)),
        tracker=pick(s.tracker, lambda: Tracker(cfg.track, camera)) if on else None,
        assessor=pick(s.assessor, lambda: Assessor(cfg.assess)) if on else None,
        avoider=pick(s.avoider, lambda: Avoider(cfg.avoid, camera)) if avoid_on else None,
    )


class StageTimer:
    """Milliseconds per stage of one frame: ``with timer("tbd"): ...`` adds the block's
    wall time to ``timer.ms["tbd"]``, so a stage timed in several blocks is their sum.

    Examples
    --------
    >>> timer = StageTimer()
    >>> with timer("detect"):
    ...     pass
    >>> list(timer.ms), timer.ms["detect"] >= 0.0
    (['detect'], True)
    """

    __slots__ = ("ms",)

    def __init__(self, ms: dict[str, float] | None = None) -> None:
        self.ms: dict[str, float] = {} if ms is None else ms

    def __call__(self, stage: str) -> "_Block":
        return _Block(self.ms, stage)

    def start(self, stage: str) -> None:
        """Give ``stage`` its place in :attr:`ms` (0 ms) before it is timed."""
        self.ms.setdefault(stage, 0.0)


class _Block:
    __slots__ = ("_ms", "_stage", "_t0")

    def __init__(self, ms: dict[str, float], stage: str) -> None:
        self._ms, self._stage, self._t0 = ms, stage, 0.0

    def __enter__(self) -> None:
        self._t0 = time.perf_counter()

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._ms[self._stage] = self._ms.get(self._stage, 0.0) + (time.perf_counter() - self._t0) * 1e3
