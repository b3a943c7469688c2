"""The whole flight pipeline, one frame at a time (flight core).

::

    frame ─► Stabiliser ─► SkyMasker ─► Enhancer ─► TBD filter ─► Detector ─► Tracker ─► Assessor ─► Avoider
             (raw→ref)     (sky only)   (morphology) (HMM/bank)    (+contrast, (angles)   (alerts)   (command)
                                                                    size; ref→raw)

Everything the pipeline reports is in raw-frame pixel coordinates: detections
are found in the stabilised (reference) image and mapped back through the
frame's :class:`~saa.core.types.Transform`. When the stabiliser re-bases its
reference (``Transform.rebase``), the temporal filter's belief is moved with it
instead of being restarted.

:meth:`Pipeline.step` is for live use (and the closed loop, whose command feeds the next
frame); :meth:`Pipeline.run` iterates a source, with the next frames' front stages
(stabilise, enhance) in a forked worker process (:mod:`saa.pipeline.forked`) or on a worker thread
while this frame's back stages (from the sky mask on) run.
The stages are built from the config, or given (:class:`~saa.pipeline.stages.Stages`);
the temporal filter is built on the first frame (it needs the image size).
"""

from __future__ import annotations

import math
import threading
import time
from collections import defaultdict, deque
from concurrent.futures import Future, ThreadPoolExecutor
import dataclasses
from dataclasses import dataclass, field
from typing import Any, Iterable, Iterator

import cv2
import numpy as np
from numpy.typing import NDArray

from ..core.camera import Camera
from .ahead import ForkAhead, Front, ThreadAhead, cpus, opencv_threads_per_process
from ..detect.classifier import CandidateClassifier, classifier_filter_threshold
from ..core.frame import Frame
from ..core.types import Alert, Command, Detections, Track, Transform
from ..detect.base import DetectorProtocol
from ..detect.declare import DeclarationGate
from ..detect.hold import ResolvedHold
from ..detect.photometry import blob_measure
from ..enhance.base import EnhancerProtocol
from ..enhance.enhancer import Enhancer
from ..enhance.skymask import SkyMasker
from ..stabilise import StabiliserProtocol
from ..tbd import TBDOutput, TemporalFilter, make_filter
from .config import PipelineConfig
from .stages import Stages, StageTimer, build_stages

STAGES = ("stabilise", "skymask", "enhance", "tbd", "detect", "track", "assess", "avoid")

#: ``threads="auto"`` tries both modes on frames 2 .. TUNE_FRAMES - 1 (16 frames each).
TUNE_FRAMES = 34


@dataclass(frozen=True)
class FrameResult:
    """Everything the pipeline concluded from one frame (raw-frame coordinates).

    Attributes
    ----------
    index, time_s : int, float
        The frame.
    transform : Transform
        Raw -> reference motion estimate used for this frame.
    statistic : float
        Test statistic gamma_k of the temporal filter.
    detections : Detections
        Declared detections (N = 0 when none).
    candidates : Detections
        The strongest ``candidates_k`` peaks regardless of the threshold (for evaluation).
    tracks, alerts : list
        Live tracks and their assessments.
    command : Command
        Avoidance command (inactive when there is no conflict).
    ms : dict of str to float
        Milliseconds spent per stage on this frame.
    """

    index: int
    time_s: float
    transform: Transform
    statistic: float
    detections: Detections
    candidates: Detections
    tracks: list[Track] = field(default_factory=list)
    alerts: list[Alert] = field(default_factory=list)
    command: Command = field(default_factory=Command)
    ms: dict[str, float] = field(default_factory=dict)
    sky_fraction: float = 1.0


class Pipeline:
    """Chain the stages of :mod:`saa` for one camera.

    Parameters
    ----------
    cfg : PipelineConfig
        All stage settings.
    camera : Camera
        The camera model (from the source and/or the config).
    state : StateLog-like, optional
        The platform's attitude log (``state.csv``), for the inertial stabiliser's
        time alignment; without it the stabiliser uses each frame's attitude.
    stages : Stages, optional
        Replacement stages, one per role; those left None are built from ``cfg``
        (:func:`saa.pipeline.stages.build_stages`).
    threads : bool or "auto"
        Worker threads: the sky mask runs on one while the enhancer runs (both only read
        the stabilised image), the detection candidates while tracking runs; the clutter front end and the tile-local filter split their
        element-wise passes over two threads, and the filter advances its second tiling on
        one (:class:`saa.enhance.clutter.ClutterFilter`, :class:`saa.tbd.local.LocalHMMFilter`).
        The results are the same either way; only the time differs, and which is faster
        depends on the machine and its load. ``"auto"`` (default): sequential for images
        under 256 x 256 pixels; otherwise frames 2-33 of :meth:`step` alternate between the
        two (blocks of two frames) and the faster (lower quartile of the step times) is kept.
        With the threads the ``skymask`` timing is the wait for the mask after the enhancer,
        not its cost. :meth:`run` / :meth:`iterate` use the two cores differently: unless
        ``threads`` is False (or ``"auto"`` finds one CPU), they run the front stages one
        frame ahead with every stage's own threads off (:attr:`pipelined`).
    ahead : {"auto", "process", "thread"}
        Where :meth:`iterate` runs the front stages ahead: in a forked worker process
        (:mod:`saa.pipeline.forked`: its own interpreter lock; ``"auto"``: on Linux, in a process that
        may have children) or on a worker thread. The same results.

    Examples
    --------
    >>> import numpy as np
    >>> from saa.core.frame import Frame
    >>> cam = Camera.from_hfov(51.0, 64, 48)
    >>> p = Pipeline(PipelineConfig(), cam)
    >>> r = p.step(Frame(0, 0.0, np.full((48, 64), 120, np.uint8)))
    >>> len(r.detections)
    0
    """

    def __init__(self, cfg: PipelineConfig, camera: Camera, state: Any | None = None, *,
                 stages: Stages | None = None, threads: bool | str = "auto", ahead: str = "auto") -> None:
        if threads not in (True, False, "auto"):
            raise ValueError(f"threads: must be true, false or 'auto', got {threads!r}")
        if ahead not in ("auto", "process", "thread"):
            raise ValueError(f"ahead: must be 'auto', 'process' or 'thread', got {ahead!r}")
        self.ahead = ahead
        #: OpenCV's threads in each process while the front runs in a forked one; None: shared
        #: out (:func:`saa.pipeline.ahead.opencv_threads_per_process`)
        self.opencv_threads: int | None = None
        if cfg.declare.enabled and cfg.classifier.enabled and cfg.detect.threshold is None:
            g = classifier_filter_threshold(cfg.classifier)     # the classifier's operating point
            if g is not None:
                cfg = cfg.with_stage("detect", threshold=g)
        self.cfg = cfg
        self.threads: bool | str = threads
        self._threads_on = threads is True
        self.overlap = self._threads_on and cfg.skymask.enabled
        self._tune: dict[bool, list[float]] | None = {True: [], False: []} if threads == "auto" else None
        self._tuned_frames = 0
        self._ahead = False                  # inside iterate, the front stages one frame ahead
        self._pools: dict[str, ThreadPoolExecutor] = {}
        self.camera = camera
        built = build_stages(cfg, camera, state, stages=stages)
        assert (built.stabiliser is not None and built.skymasker is not None        # built
                and built.enhancer is not None and built.detector is not None)
        self.stabiliser: StabiliserProtocol = built.stabiliser
        self.skymasker: SkyMasker = built.skymasker
        self.enhancer: EnhancerProtocol = built.enhancer
        self.detector: DetectorProtocol = built.detector
        self.gate = None if not cfg.declare.enabled else (     # the rule gate or the learned one
            CandidateClassifier(cfg.declare, cfg.classifier) if cfg.classifier.enabled else DeclarationGate(cfg.declare))
        self.confirm = cfg.detect.persistence()     # k-of-n persistence of new declarations
        self.holder = ResolvedHold(cfg.hold) if (cfg.hold.enabled and cfg.track_enabled) else None
        self.tracker = built.tracker
        self.assessor = built.assessor
        self.avoider = built.avoider
        self.tbd: TemporalFilter | None = built.filter
        # with the front ahead (iterate), the sky mask runs in the back when the clutter front
        # end makes the front the longer half (measured in docs/clutter.md)
        self.mask_in_back = isinstance(self.enhancer, Enhancer) and self.enhancer.clutter_enabled
        self._use_threads(self._threads_on)
        self._zeros: NDArray[np.float32] | None = None
        self._ground: NDArray[np.uint8] | None = None
        self._sky_kept: tuple[NDArray[np.bool_] | None, float] = (None, 1.0)   # (mask, sky fraction)
        self.total_ms: dict[str, float] = defaultdict(float)
        self.wall_ms = 0.0
        self.frames = 0
        self._control_lock = threading.Lock()
        self._pending: dict[str, Any] = {}
        self.avoidance_on = self.avoider is not None

    # ------------------------------------------------------------------ operator controls
    def set_threshold(self, value: float) -> None:
        """Operator control, from any thread: the detection threshold from the next frame on."""
        if not math.isfinite(float(value)):
            raise ValueError(f"threshold must be a finite number, got {value!r}")
        with self._control_lock:
            self._pending["threshold"] = float(value)

    def set_avoidance(self, on: bool) -> None:
        """Operator control, from any thread: avoidance on or off from the next frame on (off:
        every command inactive; on again: the avoider starts afresh)."""
        if self.avoider is None and on:
            raise ValueError("avoidance is off in this pipeline's configuration")
        with self._control_lock:
            self._pending["avoidance"] = bool(on)

    def controls(self) -> dict[str, Any]:
        """The controls in force, and those waiting for the next frame (``pending``)."""
        with self._control_lock:
            pending = dict(self._pending)
        return {"threshold": self.detector.threshold, "avoidance": self.avoidance_on, "pending": pending}

    def _apply_controls(self) -> None:
        with self._control_lock:
            pending, self._pending = self._pending, {}
        self.detector.threshold = pending.get("threshold", self.detector.threshold)
        if pending.get("avoidance", self.avoidance_on) != self.avoidance_on:
            self.avoidance_on = pending["avoidance"]
            if self.avoidance_on:
                self.avoider.reset()

    # ------------------------------------------------------------------ live use
    def reset(self) -> None:
        """Forget everything learnt from earlier frames."""
        for stage in (self.stabiliser, self.skymasker, self.enhancer, self.detector, self.gate,
                      self.confirm, self.holder, self.tracker, self.assessor, self.avoider, self.tbd):
            if stage is not None and hasattr(stage, "reset"):
                stage.reset()
        self.total_ms.clear()
        self.wall_ms = 0.0
        self.frames = 0

    def step(self, frame: Frame) -> FrameResult:
        """Process one frame."""
        t0 = time.perf_counter()
        result = self._back(frame, self._front(frame), t0)
        self.wall_ms += (time.perf_counter() - t0) * 1e3
        return result

    def _front(self, frame: Frame, out: NDArray[np.float32] | None = None) -> Front:
        """Stabilise, sky mask and enhance one frame: the stages that depend on earlier frames
        only through their own state (never on the temporal filter, the declaration gate or
        the tracker), so :meth:`iterate` can run them one frame ahead (``out``: where the
        enhancer may write ``Y``, :meth:`saa.enhance.enhancer.Enhancer.step`)."""
        if frame.image.shape != self.camera.shape:
            h, w = frame.image.shape[:2]
            raise ValueError(
                f"{frame.name or f'frame {frame.index}'}: size {w}x{h} differs from the camera's "
                f"{self.camera.width}x{self.camera.height}"
            )
        timer = StageTimer()
        with timer("stabilise"):
            image, transform = self.stabiliser.step(frame)
        rebased = transform.rebase is not None

        if self.overlap:
            # the sky mask and the enhancer both only read the stabilised image: the mask runs
            # on a worker thread while the enhancer runs here (OpenCV and NumPy release the GIL)
            job = self._worker("skymask").submit(self.skymasker.step, image, refresh=rebased)
            timer.start("skymask")
            try:
                with timer("enhance"):
                    Y = self.enhancer.step(image, refresh=rebased)
            finally:                                   # never leave the mask job running
                with timer("skymask"):                 # the wait for the mask only
                    mask = job.result()
        elif self._ahead and self.mask_in_back:
            # ahead (iterate) with the clutter front end: the sky mask is the back's
            # (:meth:`_sky`), which has less to do per frame; the same results. ``out``: the
            # worker process's shared buffer for Y (:class:`ForkAhead`)
            assert isinstance(self.enhancer, Enhancer)                # mask_in_back
            with timer("enhance"):
                Y = self.enhancer.step(image, refresh=rebased, out=out)
            return Front(image, transform, Y, None, timer.ms)
        else:
            with timer("skymask"):
                mask = self.skymasker.step(image, refresh=rebased)
            with timer("enhance"):
                Y = self.enhancer.step(image, refresh=rebased)
        with timer("enhance"):
            Y, sky = self._mask_ground(Y, mask)
        return Front(image, transform, Y, sky, timer.ms)

    def _mask_ground(self, Y: NDArray[np.float32], mask: NDArray[np.bool_]
                     ) -> tuple[NDArray[np.float32], float]:
        """``(Y, sky fraction)``: ``Y`` zeroed outside the sky ``mask`` (:meth:`_zero_ground`).
        The fraction and the ground are kept for a read-only ``mask`` handed out again (the
        :class:`saa.enhance.skymask.SkyMasker` hands out the same one while it is unchanged)."""
        if mask is not self._sky_kept[0] or mask.flags.writeable:
            m8 = mask.view(np.uint8)
            n_sky = cv2.countNonZero(m8)
            if self._ground is None or self._ground.shape != mask.shape:
                self._ground = np.empty(mask.shape, np.uint8)
            cv2.compare(m8, 0, cv2.CMP_EQ, dst=self._ground)    # 255 on the ground
            self._sky_kept = (mask, n_sky / mask.size)
        if self._sky_kept[1] < 1.0:
            Y = self._zero_ground(Y, self._ground)
        return Y, self._sky_kept[1]

    def _sky(self, front: Front) -> Front:
        """``front`` with its sky mask applied, when the front left it to the back (ahead)."""
        if front.sky_fraction is not None:
            return front
        with StageTimer(front.ms)("skymask"):
            mask = self.skymasker.step(front.image, refresh=front.transform.rebase is not None)
        Y, sky = self._mask_ground(front.Y, mask)
        return dataclasses.replace(front, Y=Y, sky_fraction=sky)

    def _back(self, frame: Frame, front: Front, t0: float) -> FrameResult:
        """The temporal filter, detection, tracking, assessment and avoidance of one frame whose
        :meth:`_front` is done (``t0``: when its processing started, for ``threads="auto"``)."""
        if self._pending:
            self._apply_controls()
        front = self._sky(front)
        timer = StageTimer(front.ms)
        with timer("tbd"):
            out = self._filter(front)
        with timer("detect"):
            detections, job = self._detect(frame, front, out)
        tracks: list[Track] = []
        alerts: list[Alert] = []
        command = Command()
        try:
            with timer("track"):
                if self.tracker is not None:
                    tracks = self.tracker.step(frame.time_s, detections, frame.attitude)
                    if self.holder is not None:
                        self.holder.update(tracks)
            with timer("assess"):
                if self.assessor is not None:
                    alerts = self.assessor.step(frame.time_s, tracks)
            with timer("avoid"):
                if self.avoider is not None and self.avoidance_on:
                    command = self.avoider.step(frame.time_s, tracks, alerts)
        finally:
            with timer("detect"):                      # the wait for the candidates
                cand = job.result() if job is not None else None
        with timer("detect"):                          # the candidates (without the worker)
            candidates = self._candidates(out, cand, front.transform)

        for k, v in timer.ms.items():
            self.total_ms[k] += v
        self.frames += 1
        if self._tune is not None and not self._ahead:
            self._tune_threads(time.perf_counter() - t0)
        return FrameResult(frame.index, frame.time_s, front.transform, float(out.statistic), detections,
                           candidates, tracks, alerts, command, timer.ms, front.sky_fraction)

    def _filter(self, front: Front) -> TBDOutput:
        """The temporal filter's output on ``front.Y``, the declaration memories moved into a
        new reference and the gate's rejected structures removed from ``Y`` first."""
        transform, Y = front.transform, front.Y
        if transform.rebase is not None:       # carry the declaration memories into the new reference
            self.confirm.shift(transform.rebase)
            if self.gate is not None:
                self.gate.rebase(transform.rebase)
        if self.gate is not None and self.gate.active:  # remove the rejected structures (Y is owned here)
            self.gate.suppress(Y)
        if self.tbd is None:
            self.tbd = make_filter(self.cfg.tbd, Y.shape)
            self._use_threads(self._threads_on)
        elif transform.rebase is not None:
            self.tbd.shift(transform.rebase)
        return self.tbd.step(Y)

    def _detect(self, frame: Frame, front: Front, out: TBDOutput
                ) -> tuple[Detections, Future[Any] | None]:
        """This frame's detections (raw-frame pixels): the detector, the declaration gate, the
        persistence rule, the blobs' centroids and photometry, the held resolved targets; and
        the candidates' job when it runs on a worker thread while tracking runs."""
        image, transform = front.image, front.transform
        det_ref = self.detector.step(out, image)
        if self.gate is not None:
            det_ref = self.gate.step(out, image, self.detector, det_ref, raw=frame.image, transform=transform)
        keep = self.confirm.step(det_ref.xy)           # every frame, empty ones included
        if not keep.all():
            det_ref = det_ref.select(keep)
        if len(det_ref):
            xy_ref, amp, size = blob_measure(image, det_ref.xy)  # resolved blobs: their centroid
            det_ref = det_ref.with_xy(xy_ref).with_photometry(amp, size)
        detections = det_ref.with_xy(transform.to_raw(det_ref.xy)) if len(det_ref) else det_ref
        if self.holder is not None:           # high-contrast tracks the filter dropped: their blobs
            detections = self.holder.step(image, transform, detections, self.detector.threshold)
        job = None
        if self.cfg.candidates_k and self._threads_on:
            # the candidates (a search of the whole posterior) on the worker while tracking runs
            job = self._worker("candidates").submit(self.detector.candidates, out, self.cfg.candidates_k)
        return detections, job

    def _candidates(self, out: TBDOutput, cand: Any, transform: Transform) -> Detections:
        """The strongest ``candidates_k`` peaks (raw-frame pixels), from the worker's ``cand``
        or computed here."""
        k_cand = self.cfg.candidates_k
        if not k_cand:
            return Detections.empty(out.statistic)
        cxy, cscore = cand if cand is not None else self.detector.candidates(out, k_cand)
        return Detections(transform.to_raw(cxy) if len(cscore) else cxy, cscore, out.statistic)

    def _worker(self, name: str) -> ThreadPoolExecutor:
        """A one-thread pool per job kind ("candidates", "skymask", "front"), made on first
        use: the front's sky mask job must not queue behind the back's candidates job."""
        pool = self._pools.get(name)
        if pool is None:
            pool = self._pools[name] = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"saa-{name}")
        return pool

    def _use_threads(self, on: bool) -> None:
        """Switch every worker thread on or off (the filter's only from 256 x 256 pixels)."""
        self._threads_on = on
        self.overlap = on and self.cfg.skymask.enabled
        self.enhancer.parallel = on
        if self.tbd is not None:
            h, w = self.camera.shape
            self.tbd.parallel = on and h * w >= 1 << 16

    def _tune_threads(self, step_s: float) -> None:
        """``threads="auto"``: frames 2-33 alternate between threads on and off in blocks of
        two (on 2-3, off 4-5, ...), then the faster stays, by the lower quartile of each
        mode's step times. Blocks and quartile keep a stage whose cost repeats every 2-4
        frames (``skymask.update_every``) from deciding: with single frames alternating,
        every costly frame fell in one mode."""
        assert self._tune is not None
        k = self._tuned_frames
        self._tuned_frames += 1
        h, w = self.camera.shape
        if h * w < 1 << 16:
            self._tune = None                                       # small images: sequential
            return
        if k >= 2:
            self._tune[self._threads_on].append(step_s)
        if k + 1 >= TUNE_FRAMES:
            q = {m: float(np.percentile(v, 25)) for m, v in self._tune.items()}
            self._use_threads(q[True] < q[False])
            self._tune = None
        else:
            self._use_threads(k + 1 < 2 or ((k + 1 - 2) // 2) % 2 == 0)

    @property
    def threads_on(self) -> bool:
        """Whether the worker threads are in use now."""
        return self._threads_on

    def _zero_ground(self, Y: NDArray[np.float32], ground: NDArray[np.uint8]) -> NDArray[np.float32]:
        """``Y`` zeroed where ``ground`` (255), in place: the enhancer's output is owned here
        for the frame (no per-frame allocation; only the ground is written)."""
        if self._zeros is None or self._zeros.shape != Y.shape:
            self._zeros = np.zeros(Y.shape, np.float32)
        if not (Y.dtype == np.float32 and Y.flags.writeable and Y.flags.c_contiguous):
            Y = np.array(Y, np.float32)
        cv2.copyTo(self._zeros, ground, Y)
        return Y

    def run(self, frames: Iterable[Frame], *, lookahead: int = 2) -> Iterator[FrameResult]:
        """Process frames in order, yielding one result per frame (:meth:`iterate`)."""
        for _, result in self.iterate(frames, lookahead=lookahead):
            yield result

    def iterate(self, frames: Iterable[Frame], *, lookahead: int = 2
                ) -> Iterator[tuple[Frame, FrameResult]]:
        """Process frames in order, yielding ``(frame, result)``; the same results as
        :meth:`step` on each frame in turn.

        When :attr:`pipelined`, the front stages (:meth:`_front`: stabilise, enhance) of the
        next ``lookahead`` frames run in a forked worker process (:mod:`saa.pipeline.forked`; or on a
        worker thread, ``ahead``) while frame ``k``'s sky mask, temporal filter, detection,
        tracking and the caller's use of the result run here: a two-stage software pipeline,
        so the frames per second approach ``1 / max(front, back)`` instead of ``1 / (front +
        back)``. The next frames are read from the source and queued before frame ``k``'s
        front is waited for. With two frames of look-ahead (default) a frame whose front
        takes longer than usual (the clutter front end's gate frames) is absorbed by the
        frames around it; a live camera wants one (each further frame waits for the camera:
        :func:`saa.runner.job.run` passes 1 for one). In a worker process the two stages
        have an interpreter lock each: on a thread they slowed each other by 27-43 % per
        frame (measured in ``docs/clutter.md``). Meanwhile every stage's own
        worker threads are off (and the ``threads="auto"`` trial of :meth:`step` waits):
        with two cores they only compete with the other stage; and with the front in a
        process, OpenCV's threads are shared out between the two processes
        (:func:`opencv_threads_per_process`; restored afterwards). The front stages
        never read what the back stages write, so the order of the results and the results
        themselves are unchanged (after the last frame the pipeline takes over the worker's
        front stages, so :meth:`step` goes on from their state); an error in a frame is
        raised when that frame's turn comes.
        """
        if lookahead not in (1, 2):
            raise ValueError(f"lookahead: must be 1 or 2, got {lookahead!r}")
        if not self.pipelined:
            for frame in frames:
                yield frame, self.step(frame)
            return
        it = iter(frames)
        clock = time.perf_counter
        saved = self._threads_on
        saved_cv = cv2.getNumThreads()
        self._use_threads(False)
        self._ahead = True
        front: ThreadAhead | ForkAhead | None = None
        try:
            fork = self._fork_ahead()
            if fork:                                 # the child inherits the setting at the fork
                cv2.setNumThreads(self.opencv_threads or opencv_threads_per_process(cpus()))
            # the worker before the first frame is read: a source's own threads (a live
            # camera's grabber) start after the fork, so the child has none of them
            front = ForkAhead(self) if fork else ThreadAhead(self)
            frame = next(it, None)
            if frame is None:
                return
            front.submit(frame)
            pending: deque[tuple[Frame, float]] = deque([(frame, clock())])
            failed: BaseException | None = None
            ended = False
            while pending:
                t_in = clock()                       # from here to the yield: the pipeline's time
                t_read = 0.0
                while not ended and len(pending) <= lookahead:
                    # the next frames are read and queued before this one's front is waited
                    # for, so the front never waits for the back to hand it a frame
                    t_src = clock()
                    try:
                        nxt = next(it, None)
                    except Exception as exc:         # raised in its turn, after this frame
                        nxt, failed = None, exc
                    t_read += clock() - t_src        # the source's time, not the pipeline's
                    if nxt is None:
                        ended = True
                    else:
                        front.submit(nxt)
                        pending.append((nxt, clock()))
                frame, t0 = pending.popleft()
                result = self._back(frame, front.result(), t0)
                self.wall_ms += (clock() - t_in - t_read) * 1e3
                yield frame, result
                if failed is not None and not pending:
                    raise failed
        finally:
            if front is not None:                    # never leave a front job running
                front.close()
            self._ahead = False
            self._use_threads(saved)
            cv2.setNumThreads(saved_cv)

    def _fork_ahead(self) -> bool:
        """Whether :meth:`iterate` runs the front ahead in a forked process: ``ahead =
        "process"``, or ``"auto"`` where a fork is possible (:func:`saa.pipeline.forked.available`)."""
        from .forked import available

        return self.ahead == "process" or (self.ahead == "auto" and available())

    @property
    def pipelined(self) -> bool:
        """Whether :meth:`iterate` runs the front stages one frame ahead: ``threads`` True, or
        ``"auto"`` with two or more CPUs, and images of 256 x 256 pixels or more."""
        h, w = self.camera.shape
        return (self.threads is True or (self.threads == "auto" and cpus() >= 2)) and h * w >= 1 << 16

    # ------------------------------------------------------------------ reporting
    def timings(self) -> dict[str, dict[str, float]]:
        """Mean milliseconds per frame and the implied fps, per stage, their sum (``total``)
        and the pipeline's own wall time (``wall``: the time spent in :meth:`step` or inside
        :meth:`iterate`, not the caller's time between frames). With the front stages one
        frame ahead (:meth:`iterate`) the stages overlap, so ``wall`` is below ``total``."""
        n = max(self.frames, 1)

        def entry(ms: float) -> dict[str, float]:
            return {"ms_per_frame": ms / n, "fps": (n * 1e3 / ms) if ms > 0 else float("inf")}

        out = {k: entry(v) for k, v in self.total_ms.items()}
        out["total"] = entry(sum(self.total_ms.values()))
        out["wall"] = entry(self.wall_ms)
        return out
