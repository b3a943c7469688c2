"""Encounter geometry: scenarios specified the way encounter models specify them.

An encounter is fixed at its closest point of approach (CPA), as in the MIT
Lincoln Laboratory encounter models: the time of CPA ``tcpa_s`` from the start,
the horizontal miss distance ``hmd_m``, the vertical miss distance ``vmd_m``,
the approach angle (relative heading of the intruder, intruder heading minus
own-ship heading at CPA; 180 = head-on, 0 = same direction), and the speeds.
The intruder is placed backwards from its CPA state, so straight and turning
flight both meet the CPA parameters.

Notes
-----
Own-ship (planned path, straight or a planned coordinated turn) at CPA: position
``P_o``, velocity ``V_o``, heading ``psi_o``. Intruder at CPA: heading
``psi_i = psi_o + approach``, velocity ``V_i``. With the horizontal relative
velocity ``u = (V_i - V_o)_h`` and ``n`` the horizontal unit vector normal to
``u`` that points to the own-ship's right (``n . right_o > 0``)::

    P_i(T) = P_o(T) + hmd * n + vmd * up

so that at ``T`` the horizontal relative position is normal to the relative
velocity, ``d/dt |r_h|^2 = 2 r_h . u = 0``: ``T`` is the time of horizontal CPA
and ``|r_h(T)| = |hmd|``, ``-r_d(T) = vmd``. A positive ``hmd_m`` puts the
intruder to the own-ship's right at CPA, a positive ``vmd_m`` above it.

An intruder in a coordinated turn at constant rate ``w`` (rad/s) has heading
``psi(t) = psi_T + w (t - T)`` and horizontal position::

    n(t) = n_T + (V_h / w) (sin psi(t) - sin psi_T)
    e(t) = e_T - (V_h / w) (cos psi(t) - cos psi_T)

and bank ``atan(w V / g)``. ``T`` stays a stationary point of the horizontal
distance because the CPA condition uses the velocity at ``T``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.camera import LENSES, Camera
from ..core.errors import ConfigError
from ..core.validate import check_choice, check_range
from .ownship import G_MPS2, OwnShip, OwnShipLimits


@dataclass(frozen=True)
class IntruderSpec:
    """One intruder, specified at its closest point of approach.

    Attributes
    ----------
    tcpa_s : float
        Time of CPA from the start of the flight.
    hmd_m : float
        Horizontal miss distance, positive when the intruder is to the own-ship's right at CPA.
    vmd_m : float
        Vertical miss distance, positive when the intruder is above.
    approach_deg : float
        Relative heading at CPA (intruder heading minus own heading): 180 head-on, 0 same direction,
        +90 intruder heading to the own-ship's right (so it comes from the left).
    speed_mps : float
        Airspeed.
    wingspan_m : float
        Wing span; the silhouette scales with it (fuselage 0.8 span long, 0.11 span wide).
    turn_rate_dps : float
        Constant coordinated turn rate (positive right).
    climb_mps : float
        Constant altitude rate (positive up).
    contrast : float
        Inherent contrast against the sky, ``(L_target - L_sky) / L_sky`` at zero range;
        negative = darker than the sky (the chapter's usual case).
    """

    tcpa_s: float = 32.0
    hmd_m: float = 0.0
    vmd_m: float = 0.0
    approach_deg: float = 180.0
    speed_mps: float = 25.0
    wingspan_m: float = 10.0
    turn_rate_dps: float = 0.0
    climb_mps: float = 0.0
    contrast: float = -0.35

    def __post_init__(self) -> None:
        check_range("intruder.tcpa_s", self.tcpa_s, 0, None)
        check_range("intruder.hmd_m", self.hmd_m, -1e6, 1e6)
        check_range("intruder.vmd_m", self.vmd_m, -1e5, 1e5)
        check_range("intruder.approach_deg", self.approach_deg, -360, 360)
        check_range("intruder.speed_mps", self.speed_mps, 0, 400, lo_open=True)
        check_range("intruder.wingspan_m", self.wingspan_m, 0, 100, lo_open=True)
        check_range("intruder.turn_rate_dps", self.turn_rate_dps, -30, 30)
        check_range("intruder.climb_mps", self.climb_mps, -0.9 * self.speed_mps, 0.9 * self.speed_mps)
        check_range("intruder.contrast", self.contrast, -1, 10)


@dataclass(frozen=True)
class Scenario:
    """A complete simulated flight: encounter, camera, sky, sensor and platform motion.

    Geometry: own-ship starts at the NED origin at ``own_alt_m``, heading ``own_heading_deg``.
    Camera: ``lens`` preset (``saa.core.camera.LENSES``) unless ``hfov_deg`` is given; looks along the
    nose, pitched up by ``camera_pitch_deg``.
    Sky: ``clouds`` coverage fraction 0..1 of the sky above the horizon, drawn as a cloud layer
    ``cloud_base_m`` above the own-ship (perspective: clouds shrink toward the horizon). An
    intruder is behind the clouds (hidden where they are opaque) when it flies above the
    layer, i.e. farther along its line of sight than the layer; ``cloud_range_m`` instead
    puts every cloud at that range (controlled occlusion studies). ``horizon`` draws the ground
    below the horizon, ``visibility_m`` is the meteorological visibility of the Koschmieder
    contrast law, ``cloud_drift_dps`` turns the clouds slowly about the vertical (image motion
    the IMU does not see; 0 for none).
    Sensor: read noise and shot noise in grey levels, ``vignetting`` the strength of the
    cos^4 fall-off (0 = none, 1 = full), ``psf_sigma_px`` the optical blur.
    Platform: ``jitter_px`` RMS image motion of the attitude jitter (pixels at the principal
    point), IMU white noise and bias (standard deviations, degrees) and time offset of the
    attitude record (``imu_offset_s > 0``: the record lags the image); ``jitter_walk_px`` adds a
    random walk of pitch and yaw (RMS step per frame, px), ``roll_osc_deg``/``roll_osc_hz`` a roll
    oscillation; ``imu_fault`` injects a fault into the record (:data:`saa.sim.platform.IMU_FAULTS`).
    Rendering: ``snr`` holds every target's peak SNR (see :mod:`saa.sim.sensor`) at this value;
    ``None`` uses physical contrast.
    """

    name: str = "custom"
    description: str = ""
    intruders: tuple[IntruderSpec, ...] = (IntruderSpec(),)
    own_speed_mps: float = 25.0
    own_heading_deg: float = 0.0
    own_alt_m: float = 300.0
    own_turn_rate_dps: float = 0.0
    own_turn_start_s: float = 0.0
    duration_s: float = 30.0
    fps: float = 15.0
    width: int = 1024
    height: int = 768
    lens: str = "wide51"
    hfov_deg: float | None = None
    camera_pitch_deg: float = 0.0
    clouds: float = 0.15
    cloud_range_m: float | None = None
    cloud_base_m: float = 1500.0
    cloud_drift_dps: float = 0.01
    horizon: bool = False
    visibility_m: float = 10000.0
    sky_horizon_grey: float = 200.0
    sky_zenith_grey: float = 150.0
    ground_grey: float = 95.0
    read_noise_grey: float = 1.5
    shot_gain: float = 0.02
    vignetting: float = 0.0
    psf_sigma_px: float = 0.65
    jitter_px: float = 1.0
    imu_noise_deg: float = 0.02
    imu_bias_deg: float = 0.1
    imu_offset_s: float = 0.0
    jitter_walk_px: float = 0.0
    roll_osc_deg: float = 0.0
    roll_osc_hz: float = 0.3
    imu_fault: str = ""
    snr: float | None = None
    ownship_limits: OwnShipLimits = field(default_factory=OwnShipLimits)

    def __post_init__(self) -> None:
        object.__setattr__(self, "intruders", tuple(self.intruders))
        for it in self.intruders:
            if not isinstance(it, IntruderSpec):
                raise ConfigError(f"scenario.intruders: expected IntruderSpec, got {type(it).__name__}")
        check_range("scenario.own_speed_mps", self.own_speed_mps, 0, 400, lo_open=True)
        check_range("scenario.own_heading_deg", self.own_heading_deg, -360, 360)
        check_range("scenario.own_alt_m", self.own_alt_m, 0, 20000)
        check_range("scenario.own_turn_rate_dps", self.own_turn_rate_dps, -30, 30)
        check_range("scenario.own_turn_start_s", self.own_turn_start_s, 0, None)
        check_range("scenario.duration_s", self.duration_s, 0, 3600, lo_open=True)
        check_range("scenario.fps", self.fps, 0, 1000, lo_open=True)
        check_range("scenario.width", self.width, 16, 8192, integer=True)
        check_range("scenario.height", self.height, 16, 8192, integer=True)
        check_choice("scenario.lens", self.lens, LENSES)
        if self.hfov_deg is not None:
            check_range("scenario.hfov_deg", self.hfov_deg, 1, 120)
        check_range("scenario.camera_pitch_deg", self.camera_pitch_deg, -30, 30)
        check_range("scenario.clouds", self.clouds, 0, 1)
        if self.cloud_range_m is not None:
            check_range("scenario.cloud_range_m", self.cloud_range_m, 0, None, lo_open=True)
        check_range("scenario.cloud_base_m", self.cloud_base_m, 10, 20000)
        check_range("scenario.cloud_drift_dps", self.cloud_drift_dps, -5, 5)
        check_range("scenario.visibility_m", self.visibility_m, 0, None, lo_open=True)
        for f in ("sky_horizon_grey", "sky_zenith_grey", "ground_grey"):
            check_range(f"scenario.{f}", getattr(self, f), 1, 254)
        check_range("scenario.read_noise_grey", self.read_noise_grey, 0, 50)
        check_range("scenario.shot_gain", self.shot_gain, 0, 5)
        check_range("scenario.vignetting", self.vignetting, 0, 1)
        check_range("scenario.psf_sigma_px", self.psf_sigma_px, 0.2, 5)
        check_range("scenario.jitter_px", self.jitter_px, 0, 100)
        check_range("scenario.imu_noise_deg", self.imu_noise_deg, 0, 10)
        check_range("scenario.imu_bias_deg", self.imu_bias_deg, 0, 10)
        check_range("scenario.imu_offset_s", self.imu_offset_s, -1, 1)
        check_range("scenario.jitter_walk_px", self.jitter_walk_px, 0, 50)
        check_range("scenario.roll_osc_deg", self.roll_osc_deg, 0, 20)
        check_range("scenario.roll_osc_hz", self.roll_osc_hz, 0, 10)
        from .platform import check_fault  # the fault names live with the IMU model

        check_fault("scenario.imu_fault", self.imu_fault)
        if self.snr is not None:
            check_range("scenario.snr", self.snr, 0, 1000)
        if self.read_noise_grey == 0 and self.shot_gain == 0 and self.snr is not None:
            raise ConfigError("scenario.snr: needs sensor noise (read_noise_grey or shot_gain > 0)")

    @property
    def n_frames(self) -> int:
        return max(1, int(math.floor(self.duration_s * self.fps + 1e-9)))

    @property
    def field_of_view_deg(self) -> float:
        return float(self.hfov_deg if self.hfov_deg is not None else LENSES[self.lens][0])

    def camera(self) -> Camera:
        """The project's camera model for this scenario (square pixels, centred)."""
        return Camera.from_hfov(self.field_of_view_deg, self.width, self.height)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


class IntruderTrajectory:
    """Closed-form intruder motion (straight or constant-rate coordinated turn), NED metres.

    Built from the state at CPA; :meth:`state` evaluates any time.
    """

    def __init__(self, spec: IntruderSpec, position_cpa: NDArray[np.float64], heading_cpa: float) -> None:
        self.spec = spec
        self.t_cpa = float(spec.tcpa_s)
        self.p_cpa = np.asarray(position_cpa, dtype=float).copy()
        self.psi_cpa = float(heading_cpa)
        self.omega = math.radians(spec.turn_rate_dps)
        self.climb = float(spec.climb_mps)
        self.v_h = math.sqrt(max(spec.speed_mps**2 - self.climb**2, 0.0))

    def state(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64], tuple[float, float, float]]:
        """Position (3,), velocity (3,) and attitude (roll, pitch, yaw) at time ``t``."""
        dt = t - self.t_cpa
        psi = self.psi_cpa + self.omega * dt
        if abs(self.omega) < 1e-12:
            dn = self.v_h * math.cos(psi) * dt
            de = self.v_h * math.sin(psi) * dt
        else:
            k = self.v_h / self.omega
            dn = k * (math.sin(psi) - math.sin(self.psi_cpa))
            de = -k * (math.cos(psi) - math.cos(self.psi_cpa))
        pos = self.p_cpa + np.array([dn, de, -self.climb * dt])
        vel = np.array([self.v_h * math.cos(psi), self.v_h * math.sin(psi), -self.climb])
        bank = math.atan(self.omega * self.spec.speed_mps / G_MPS2)
        pitch = math.asin(self.climb / self.spec.speed_mps)
        return pos, vel, (bank, pitch, psi)


def planned_heading_cmd(scn: Scenario, t: float) -> float:
    """The own-ship's planned heading command (rad) at time ``t``: straight or a planned turn."""
    psi0 = math.radians(scn.own_heading_deg)
    return psi0 + math.radians(scn.own_turn_rate_dps) * max(0.0, t - scn.own_turn_start_s)


def make_ownship(scn: Scenario) -> OwnShip:
    """The own-ship at the start of the scenario."""
    return OwnShip([0.0, 0.0, -scn.own_alt_m], scn.own_speed_mps, math.radians(scn.own_heading_deg),
                   limits=scn.ownship_limits)


def ownship_plan(scn: Scenario, t: float, dt: float = 0.02) -> OwnShip:
    """The own-ship at time ``t`` flying its planned (open-loop) path."""
    ship = make_ownship(scn)
    n = int(round(t / dt))
    for k in range(n):
        ship.step(dt, planned_heading_cmd(scn, k * dt), 0.0)
    rest = t - n * dt
    if rest > 1e-12:
        ship.step(rest, planned_heading_cmd(scn, n * dt), 0.0)
    return ship


def place_intruder(scn: Scenario, spec: IntruderSpec) -> IntruderTrajectory:
    """Place an intruder so that it meets its CPA parameters against the planned own-ship path.

    Raises
    ------
    ConfigError
        When the relative velocity is zero (no CPA is defined).
    """
    own = ownship_plan(scn, spec.tcpa_s)
    psi_o = own.heading
    psi_i = psi_o + math.radians(spec.approach_deg)
    v_h = math.sqrt(max(spec.speed_mps**2 - spec.climb_mps**2, 0.0))
    v_i = np.array([v_h * math.cos(psi_i), v_h * math.sin(psi_i)])
    u = v_i - own.velocity[:2]
    nu = float(np.hypot(*u))
    if nu < 1e-6:
        raise ConfigError(f"scenario {scn.name}: intruder has the own-ship's velocity, so no CPA is defined")
    n = np.array([-u[1], u[0]]) / nu
    right = np.array([-math.sin(psi_o), math.cos(psi_o)])
    fwd = np.array([math.cos(psi_o), math.sin(psi_o)])
    side = float(n @ right)
    if side < -1e-9 or (abs(side) <= 1e-9 and float(n @ fwd) < 0):
        n = -n
    p = own.position.copy()
    p[:2] += spec.hmd_m * n
    p[2] -= spec.vmd_m
    return IntruderTrajectory(spec, p, psi_i)


# ---------------------------------------------------------------------- library
def _scn(name: str, description: str, *intruders: IntruderSpec, **kw: Any) -> Scenario:
    return Scenario(name=name, description=description, intruders=tuple(intruders), **kw)


#: Named scenarios. Collision courses (hmd = vmd = 0) unless stated; all in view of the 51 deg lens
#: (head-on-far uses the 17 deg lens).
SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        _scn("head-on", "head-on collision course, 25 + 25 m/s (closing 50 m/s), 10 m span, CPA at 32 s",
             IntruderSpec(tcpa_s=32.0, approach_deg=180.0, speed_mps=25.0)),
        _scn("head-on-far", "head-on collision course seen with the 17 deg lens from 5 km "
             "(25 + 25 m/s, CPA at 100 s, 95 s long)",
             IntruderSpec(tcpa_s=100.0, approach_deg=180.0, speed_mps=25.0),
             lens="narrow17", duration_s=95.0),
        _scn("converging-45", "tracks cross 45 deg off head-on (relative heading 135): intruder from "
             "22.5 deg left at constant bearing, 25 + 25 m/s, CPA at 32 s",
             IntruderSpec(tcpa_s=32.0, approach_deg=135.0, speed_mps=25.0)),
        _scn("converging-90", "perpendicular tracks (relative heading -90): intruder from 21.8 deg "
             "right at constant bearing, own 30 m/s, intruder 12 m/s, CPA at 32 s",
             IntruderSpec(tcpa_s=32.0, approach_deg=-90.0, speed_mps=12.0, wingspan_m=8.0),
             own_speed_mps=30.0),
        _scn("overtaking", "own-ship 30 m/s overtakes a 15 m/s intruder of 5 m span on the same "
             "heading, CPA at 32 s",
             IntruderSpec(tcpa_s=32.0, approach_deg=0.0, speed_mps=15.0, wingspan_m=5.0),
             own_speed_mps=30.0),
        _scn("crossing", "NOT a collision course: intruder from the right crosses ahead "
             "(relative heading -90, 25 + 25 m/s, passes 400 m ahead-left at CPA 30 s), "
             "sweeping across the image",
             IntruderSpec(tcpa_s=30.0, approach_deg=-90.0, speed_mps=25.0, hmd_m=-400.0)),
        _scn("two-intruders", "head-on near miss (hmd 50 m, vmd 10 m, CPA 32 s) and a 12 m span "
             "intruder converging from the right (relative heading -135, vmd -15 m, CPA 36 s)",
             IntruderSpec(tcpa_s=32.0, approach_deg=180.0, hmd_m=50.0, vmd_m=10.0),
             IntruderSpec(tcpa_s=36.0, approach_deg=-135.0, vmd_m=-15.0, wingspan_m=12.0)),
        _scn("turning-intruder", "head-on intruder in a 1.5 deg/s coordinated right turn, "
             "CPA 20 m right at 32 s",
             IntruderSpec(tcpa_s=32.0, approach_deg=180.0, hmd_m=20.0, turn_rate_dps=1.5)),
        _scn("no-intruder", "sky only (for false-alarm studies)"),
    )
}
SCENARIOS["no-intruder"] = dataclasses.replace(SCENARIOS["no-intruder"], intruders=())

_INTRUDER_FIELDS = {f.name for f in dataclasses.fields(IntruderSpec)}
_SCENARIO_FIELDS = {f.name for f in dataclasses.fields(Scenario)}


def make_scenario(name: str, **overrides: Any) -> Scenario:
    """A named scenario with fields replaced.

    Keys that name :class:`Scenario` fields replace them; keys that name
    :class:`IntruderSpec` fields (``wingspan_m``, ``contrast``, ``tcpa_s``, ...)
    are applied to every intruder. ``None`` values are ignored (handy for CLI options).

    Raises
    ------
    ConfigError
        Unknown scenario name or key, or a value out of range.

    Examples
    --------
    >>> s = make_scenario("head-on", snr=4.0, lens="narrow17", wingspan_m=11.0)
    >>> s.snr, s.lens, s.intruders[0].wingspan_m
    (4.0, 'narrow17', 11.0)
    """
    if name not in SCENARIOS:
        raise ConfigError(f"scenario: unknown name {name!r} (known: {', '.join(SCENARIOS)})")
    base = SCENARIOS[name]
    top: dict[str, Any] = {}
    intr: dict[str, Any] = {}
    for k, v in overrides.items():
        if v is None:
            continue
        if k in _SCENARIO_FIELDS and k != "name":
            top[k] = v
        elif k in _INTRUDER_FIELDS:
            intr[k] = v
        else:
            raise ConfigError(f"scenario.{k}: unknown key (known: {', '.join(sorted(_SCENARIO_FIELDS | _INTRUDER_FIELDS))})")
    if intr:
        top["intruders"] = tuple(dataclasses.replace(i, **intr) for i in top.get("intruders", base.intruders))
    try:
        return dataclasses.replace(base, **top)
    except TypeError as exc:  # pragma: no cover - guarded above
        raise ConfigError(f"scenario: {exc}") from None


def scenario_from_dict(d: dict[str, Any]) -> Scenario:
    """Rebuild a :class:`Scenario` from :meth:`Scenario.to_dict` (e.g. a flight's meta.json)."""
    d = dict(d)
    d["intruders"] = tuple(IntruderSpec(**i) for i in d.get("intruders", ()))
    if isinstance(d.get("ownship_limits"), dict):
        d["ownship_limits"] = OwnShipLimits(**d["ownship_limits"])
    unknown = set(d) - _SCENARIO_FIELDS
    if unknown:
        raise ConfigError(f"scenario.{sorted(unknown)[0]}: unknown key")
    return Scenario(**d)
