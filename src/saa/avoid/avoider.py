"""Bearing-based avoidance control (chapter section 10.6.2), flight core.

The avoider turns the own-ship away from a threatening intruder by driving the
intruder's image away from the *least desired bearing* ``lambda_d``, through
the image interaction matrix of a point feature (image-based visual servoing),
then returns to the original course once the conflict has been clear for a
hold time.

* error function (the chapter's eq. 10.5, derived here):
  ``Gamma(lambda) = Phi_max exp(-c (lambda - lambda_d)^2)``;
* control law ``u = -eta L^+ e`` with ``L`` the interaction matrix of a point
  (Chaumette and Hutchinson 2006, eq. 11), of which only the yaw column is actuated:
  ``r_cmd = eta sigma Gamma w(x, y)``, ``w`` in (0, 1], 1 on the horizon;
* heading command ``psi_c[k] = clip(psi_c[k-1] + clip(r_cmd, +-rate_max) dt, +-psi_max)``;
* turn sense against the side on which the intruder will pass (right when it is dead
  ahead), vertical sense away from its elevation, both latched for the conflict;
* well-clear escape: for the conflict's duration ``|psi_c| >= min(rate_max t, psi_e)``
  in the turn sense (``psi_e = 90 deg``: the own-ship abeam a head-on intruder's track).

The derivations are in the Notes of :class:`Avoider`.

References
----------
Lai, Ford, Mejias, O'Shea, Walker, "See and Avoid Using Onboard Computer
Vision", section 10.6.2. F. Chaumette and S. Hutchinson, "Visual servo
control, part I: basic approaches", IEEE Robotics & Automation Magazine 13(4),
2006 (eq. 11, the interaction matrix of a point).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.camera import Camera
from ..core.types import Alert, Command, Track
from ..core.validate import check_choice, check_range

_LEVEL_RANK = {"none": 0, "advisory": 1, "warning": 2}


# --------------------------------------------------------------------------- config
@dataclass(frozen=True)
class AvoidConfig:
    """Settings of the avoidance law (angles in degrees, rates in deg/s).

    Attributes
    ----------
    phi_max_deg : float
        ``Phi_max``, the maximum of the error function (eq. 10.5), in (0, 90].
    lambda_d_deg : float
        ``lambda_d``, the least desired target bearing, in [-90, 90].
    c_per_rad2 : float
        ``c``, the gain of the exponential error function (1/rad^2), > 0.
    eta_per_s : float
        ``eta``, the control-law gain (1/s), > 0.
    heading_rate_max_dps : float
        Rate limit of the heading command, > 0.
    heading_max_deg : float
        Magnitude limit of the heading command, in (0, 180].
    dead_ahead_deg : float
        Half-width of the "dead ahead" band around ``lambda_d`` (turn right there).
    act_on : str
        Lowest alert level acted on: 'warning' or 'advisory'.
    act_on_coasting : bool
        Also act on alerts of coasting tracks (no detection this frame). Off by
        default: a coasting track brings no new bearing, and tracks born of
        clutter while the image sweeps during a turn mostly coast; the conflict
        is then "clear" and held, and resumes when the track is seen again. The
        threat of the conflict in progress is the exception: while it coasts
        (the escape itself sweeps the image and costs detections) the law keeps
        acting on its predicted line of sight, until the tracker drops it.
    hold_s : float
        Time clear of conflict before returning to course.
    return_rate_dps : float
        Rate at which the heading command returns to 0.
    climb_rate_mps : float
        Vertical escape speed (0 disables the vertical escape).
    vertical_deg : float
        Target elevation beyond which the vertical sense is away from it.
    climb_when_level : bool
        Climb when the target is near co-altitude (|elevation| <= vertical_deg).
    max_dt_s : float
        Longest frame gap integrated at once (a longer gap is clipped to this).
    hold_past_ttc_s : float
        The hold also lasts until this long after the predicted time of
        collision of the last acting alert (``Alert.ttc_s``), when one was given:
        a target that left the field of view is still there until it has passed.
    ttc_trust_s : float
        Predicted times to collision longer than this are ignored for the hold.
    sense_memory_s : float
        A conflict that starts within this time of the end of the previous one
        keeps its turn and vertical senses (the same encounter, seen again after
        the track was lost): no reversal towards the intruder on a false track.
    pass_side_sigma : float
        The turn is against the intruder's bearing drift when the drift exceeds
        this many of its one-sigma (0 disables: always away from its side).
    escape_heading_deg : float
        Well-clear escape: while a conflict lasts (avoiding or holding) the heading
        command is at least this far in the turn sense, approached at
        ``heading_rate_max_dps`` (0 disables; at most ``heading_max_deg``).
    """

    phi_max_deg: float = 30.0
    lambda_d_deg: float = 0.0
    c_per_rad2: float = 15.0
    eta_per_s: float = 0.6
    heading_rate_max_dps: float = 12.0
    heading_max_deg: float = 90.0
    dead_ahead_deg: float = 1.0
    act_on: str = "warning"
    act_on_coasting: bool = False
    hold_s: float = 8.0
    return_rate_dps: float = 4.0
    climb_rate_mps: float = 4.0
    vertical_deg: float = 0.5
    climb_when_level: bool = True
    max_dt_s: float = 0.5
    hold_past_ttc_s: float = 3.0
    sense_memory_s: float = 20.0
    ttc_trust_s: float = 60.0
    pass_side_sigma: float = 2.0
    escape_heading_deg: float = 90.0

    def __post_init__(self) -> None:
        check_range("avoid.phi_max_deg", self.phi_max_deg, 0, 90, lo_open=True)
        check_range("avoid.lambda_d_deg", self.lambda_d_deg, -90, 90)
        check_range("avoid.c_per_rad2", self.c_per_rad2, 0, None, lo_open=True)
        check_range("avoid.eta_per_s", self.eta_per_s, 0, None, lo_open=True)
        check_range("avoid.heading_rate_max_dps", self.heading_rate_max_dps, 0, 360, lo_open=True)
        check_range("avoid.heading_max_deg", self.heading_max_deg, 0, 180, lo_open=True)
        check_range("avoid.dead_ahead_deg", self.dead_ahead_deg, 0, 90)
        check_choice("avoid.act_on", self.act_on, ("warning", "advisory"))
        check_choice("avoid.act_on_coasting", self.act_on_coasting, (True, False))
        check_range("avoid.hold_s", self.hold_s, 0, None)
        check_range("avoid.return_rate_dps", self.return_rate_dps, 0, 360, lo_open=True)
        check_range("avoid.climb_rate_mps", self.climb_rate_mps, 0, 50)
        check_range("avoid.vertical_deg", self.vertical_deg, 0, 90)
        check_choice("avoid.climb_when_level", self.climb_when_level, (True, False))
        check_range("avoid.max_dt_s", self.max_dt_s, 0, None, lo_open=True)
        check_range("avoid.hold_past_ttc_s", self.hold_past_ttc_s, 0, None)
        check_range("avoid.ttc_trust_s", self.ttc_trust_s, 0, None)
        check_range("avoid.sense_memory_s", self.sense_memory_s, 0, None)
        check_range("avoid.pass_side_sigma", self.pass_side_sigma, 0, 100)
        check_range("avoid.escape_heading_deg", self.escape_heading_deg, 0, self.heading_max_deg)


# --------------------------------------------------------------------------- pure functions
def error_function(
    bearing: ArrayLike, *, phi_max: float, lambda_d: float = 0.0, c: float
) -> NDArray[np.float64]:
    """The exponential error function of the target bearing (eq. 10.5, derived).

    Parameters
    ----------
    bearing : array_like, radians
        Target bearing ``lambda`` (positive right).
    phi_max : float, radians
        ``Phi_max``, the maximum heading command (the value at ``lambda_d``).
    lambda_d : float, radians
        The least desired target bearing.
    c : float, 1/rad^2
        Positive gain.

    Returns
    -------
    ndarray of float64, radians, same shape as ``bearing``

    Notes
    -----
    ``Gamma(lambda) = Phi_max * exp(-c * (lambda - lambda_d)^2)``; see the module
    docstring for why this form.

    Examples
    --------
    >>> float(error_function(0.0, phi_max=0.5, c=15.0))
    0.5
    >>> round(float(error_function(math.radians(25.5), phi_max=1.0, c=15.0)), 3)
    0.051
    """
    lam = np.asarray(bearing, dtype=float)
    return phi_max * np.exp(-c * (lam - lambda_d) ** 2)


def interaction_matrix(x: float, y: float, depth: float = 1.0) -> NDArray[np.float64]:
    """Interaction matrix ``L`` (2, 6) of a point in normalised image coordinates.

    ``[xdot, ydot] = L @ [vx, vy, vz, wx, wy, wz]`` for the camera twist in the
    camera frame (X right, Y down, Z forward); Chaumette and Hutchinson (2006),
    eq. 11. ``depth`` is ``Z`` (m); only the translational columns use it.
    """
    if not depth > 0:
        raise ValueError(f"depth must be > 0, got {depth!r}")
    iz = 1.0 / depth
    return np.array(
        [
            [-iz, 0.0, x * iz, x * y, -(1.0 + x * x), y],
            [0.0, -iz, y * iz, 1.0 + y * y, -x * y, -x],
        ]
    )


def interaction_matrix_px(camera: Camera, bearing: float, elevation: float, depth: float = 1.0) -> NDArray[np.float64]:
    """Interaction matrix in pixel units, ``diag(fx, fy) @ L(x, y)``, for a line of sight.

    ``x = tan(bearing)``, ``y = -tan(elevation)`` (camera Y is down, elevation up).
    """
    x = math.tan(bearing)
    y = -math.tan(elevation)
    return np.diag([camera.fx, camera.fy]) @ interaction_matrix(x, y, depth)


def yaw_rate_command(
    bearing: float, elevation: float, camera: Camera, *, gamma: float, sense: int, eta: float
) -> float:
    """Yaw-rate command ``r = -eta * L_psi^+ e`` (rad/s, positive right) of the IBVS law.

    Parameters
    ----------
    bearing, elevation : float, radians
        Target line of sight.
    camera : Camera
        Supplies ``fx, fy`` (the interaction matrix in pixels).
    gamma : float, radians
        ``Gamma(bearing)`` from :func:`error_function`.
    sense : {+1, -1}
        Turn right (+1) or left (-1).
    eta : float, 1/s
        Control gain.

    Notes
    -----
    ``L_psi`` is the fifth (``omega_y`` = yaw) column of :func:`interaction_matrix_px`,
    ``e = sense * gamma * diag(fx, fy) @ [1 + x^2, 0]``; the pseudo-inverse of a
    column is ``L^T / (L^T L)``. On the horizon the result is ``eta * sense * gamma``.
    """
    if sense not in (1, -1):
        raise ValueError(f"sense must be +1 or -1, got {sense!r}")
    x = math.tan(bearing)
    y = -math.tan(elevation)
    # the column of diag(fx, fy) @ L (one product per entry) and np.linalg.pinv's steps on its SVD
    # (rcond 1e-15; the (1, 1) @ (1, 2) product is one product per entry): the same floats,
    # without the general routine's overhead
    L_psi = np.array([camera.fx * -(1.0 + x * x), camera.fy * (-x * y)])
    u, s, vt = np.linalg.svd(L_psi.reshape(2, 1), full_matrices=False)
    s0 = float(s[0])
    s_inv = 1.0 / s0 if s0 > 1e-15 * s0 else 0.0
    p0, p1 = float(vt[0, 0]) * (s_inv * float(u[0, 0])), float(vt[0, 0]) * (s_inv * float(u[1, 0]))
    e0, e1 = sense * gamma * (camera.fx * (1.0 + x * x)), sense * gamma * 0.0
    return -eta * (0.0 + p0 * e0 + p1 * e1)  # the product sums from +0, as NumPy's does


def turn_sense(bearing: float, *, lambda_d: float = 0.0, dead_ahead: float = 0.0,
               drift: float = 0.0, drift_std: float = 0.0, pass_sigma: float = 0.0) -> int:
    """+1 (turn right) or -1 (turn left): against the side the target will pass on, else
    away from the target's side of ``lambda_d``.

    With ``pass_sigma > 0`` and a horizontal line-of-sight drift ``drift``
    (``cos(e) * a_dot``, rad/s, positive right) beyond ``pass_sigma * drift_std``,
    the target passes on the side it drifts to: turn the other way. Otherwise a
    target within ``dead_ahead`` radians of ``lambda_d`` gives a right turn (rules
    of the air, head-on: both alter course to the right), and any other target a
    turn away from its side.

    Examples
    --------
    >>> turn_sense(0.2), turn_sense(-0.2), turn_sense(0.001, dead_ahead=0.01)
    (-1, 1, 1)
    >>> turn_sense(-0.05, drift=3e-3, drift_std=1e-3, pass_sigma=2.0)  # left, drifting right: pass right
    -1
    >>> turn_sense(-0.05, drift=1e-3, drift_std=1e-3, pass_sigma=2.0)  # drift too small to tell
    1
    """
    if pass_sigma > 0 and math.isfinite(drift) and abs(drift) > pass_sigma * drift_std:
        return -1 if drift > 0 else 1
    off = bearing - lambda_d
    if abs(off) <= dead_ahead:
        return 1
    return -1 if off > 0 else 1


def vertical_sense(elevation: float, *, threshold: float, climb_when_level: bool = True) -> int:
    """+1 climb, -1 descend, 0 none: away from a target clearly above or below.

    Examples
    --------
    >>> vertical_sense(0.05, threshold=0.01), vertical_sense(-0.05, threshold=0.01)
    (-1, 1)
    >>> vertical_sense(0.0, threshold=0.01), vertical_sense(0.0, threshold=0.01, climb_when_level=False)
    (1, 0)
    """
    if elevation > threshold:
        return -1
    if elevation < -threshold:
        return 1
    return 1 if climb_when_level else 0


def limit_heading(prev: float, rate: float, dt: float, *, rate_max: float, heading_max: float) -> float:
    """Integrate a heading-rate command with rate and magnitude limits (radians).

    ``clip(prev + clip(rate, -rate_max, rate_max) * dt, -heading_max, heading_max)``.
    """
    r = min(max(rate, -rate_max), rate_max)
    return min(max(prev + r * dt, -heading_max), heading_max)


def approach(value: float, target: float, step: float) -> float:
    """Move ``value`` towards ``target`` by at most ``step`` (>= 0)."""
    if abs(target - value) <= step:
        return target
    return value + math.copysign(step, target - value)


def waypoint_ne(
    position_ne: ArrayLike, course_rad: float, heading_cmd_rad: float, distance_m: float
) -> NDArray[np.float64]:
    """The avoidance waypoint (north, east) at the commanded bearing from the original course.

    Examples
    --------
    >>> np.round(waypoint_ne([0.0, 0.0], 0.0, math.pi / 2, 100.0), 9)
    array([  0., 100.])
    """
    p = np.asarray(position_ne, dtype=float).reshape(2)
    b = course_rad + heading_cmd_rad
    return p + distance_m * np.array([math.cos(b), math.sin(b)])


def select_threat(
    tracks: Sequence[Track], alerts: Sequence[Alert], *, act_on: str, coasting: bool = False,
    keep_id: int | None = None,
) -> tuple[Track, Alert] | None:
    """The track to avoid: the highest alert level at or above ``act_on``, then the
    shortest time to collision (NaN counts as infinite), then the smallest |bearing|.

    Tracks that are tentative, or coasting unless ``coasting`` or their id is
    ``keep_id`` (the threat of the conflict in progress), are not acted on.
    """
    floor = _LEVEL_RANK[act_on]
    by_id = {t.track_id: t for t in tracks}
    best: tuple[tuple[float, float, float], Track, Alert] | None = None
    for a in alerts:
        rank = _LEVEL_RANK.get(a.level, 0)
        t = by_id.get(a.track_id)
        if rank < floor or t is None or not math.isfinite(t.bearing):
            continue
        if not (t.status == "confirmed" or (t.status == "coasting" and (coasting or t.track_id == keep_id))):
            continue
        ttc = a.ttc_s if math.isfinite(a.ttc_s) else math.inf
        key = (-rank, ttc, abs(t.bearing))
        if best is None or key < best[0]:
            best = (key, t, a)
    return None if best is None else (best[1], best[2])


# --------------------------------------------------------------------------- stateful wrapper
class Avoider:
    """Stateful avoidance controller: ``step(time_s, tracks, alerts) -> Command``.

    Phases: ``idle`` -> ``avoiding`` (an acting alert) -> ``holding`` (clear of
    conflict, command held for ``hold_s``) -> ``returning`` (heading command back
    to 0) -> ``idle``. A new acting alert in any phase resumes ``avoiding``; the
    turn and vertical senses are chosen when a conflict starts and kept until the
    own-ship is back on course.

    The returned :class:`~saa.core.types.Command` carries ``heading_cmd_deg`` (the
    limited heading command relative to the original course, positive right),
    ``climb_cmd_mps`` (positive up), ``gamma`` (``Gamma`` of eq. 10.5 for the
    threat this frame, in **radians**; 0 when none), ``waypoint_bearing_deg``
    (bearing of the avoidance waypoint from the original course: the commanded
    heading; NaN when inactive) and ``reason``. For ``commands.csv`` see
    :func:`command_row` (``gamma_deg`` in degrees).

    Parameters
    ----------
    cfg : AvoidConfig
    camera : Camera
        The camera whose image the tracks refer to (intrinsics of ``L``).

    Notes
    -----
    **Error function (the chapter's eq. 10.5, lost in extraction, derived here).**
    The text asks for an exponential error function of the target bearing
    ``lambda`` with maximum heading command ``Phi_max``, least desired bearing
    ``lambda_d`` and positive gain ``c``, "maximum when lambda = lambda_d" and
    "decreasing in magnitude in an exponential manner away from lambda_d". We use
    the Gaussian form::

        Gamma(lambda) = Phi_max * exp(-c * (lambda - lambda_d)**2)          (10.5)

    with ``lambda`` and ``lambda_d`` in radians and ``c`` in 1/rad^2. It is maximal
    (``= Phi_max``) at ``lambda_d``, symmetric about it, strictly decreasing in
    ``|lambda - lambda_d|``, and ``ln Gamma`` is quadratic in the offset. We prefer
    it to the Laplacian ``exp(-c |lambda - lambda_d|)`` because it is smooth at
    ``lambda_d``: a target jittering about the least desired bearing by a
    measurement noise of ~1 mrad does not produce a command with a cusp.

    "Least desired" means the bearing at which we *least* want the target: the
    error (and so the turn) is largest there and vanishes as the target moves
    away. With ``lambda_d = 0`` (the default) the law drives the target out to the
    left or right image edge, i.e. it keeps the target away from the image centre,
    which is the behaviour the chapter describes. The gain ``c`` sets how far: the
    default ``c = 15 /rad^2`` leaves ``Gamma`` at 5 % of ``Phi_max`` at the edge of
    the 51-degree lens (25.5 deg). (``lambda_d`` may be set anywhere, e.g. to the
    image edge, if a different strategy is wanted; the turn is always away from it.)

    **Control law and the yaw-rate -> heading mapping.**
    The chapter's law is ``u = -eta * L^+ * e`` with ``L`` the interaction matrix of
    a point feature. For a normalised image point ``(x, y) = (X/Z, Y/Z)`` at depth
    ``Z`` and the camera twist ``(v, omega)`` (Chaumette and Hutchinson 2006,
    eq. 11)::

        L = [[-1/Z,   0,  x/Z,   x*y,    -(1 + x^2),   y],
             [  0,  -1/Z, y/Z, 1 + y^2,    -x*y,      -x]]

    and in pixels ``L_px = diag(fx, fy) @ L`` (this is where the camera intrinsics
    enter). The aircraft's heading channel is its yaw rate ``r``; for the
    forward-looking camera (camera Y = body z) that is the camera rotation
    ``omega_y``, so only the fifth column is actuated::

        L_psi = diag(fx, fy) @ [-(1 + x^2), -x*y]^T        (pixels per radian)

    (the rotational columns do not depend on the unknown range ``Z``). The feature
    error ``e = s - s*`` (pixels) places the goal ``s*`` a bearing ``Gamma`` further
    *away* from ``lambda_d`` on the side opposite the turn: a right turn
    (``sigma = +1``) moves the image left, so ``s*`` lies left of ``s``. With
    ``x = tan(lambda)``, ``dx/dlambda = 1 + x^2``, so::

        e = sigma * Gamma * diag(fx, fy) @ [1 + x^2, 0]^T

    with ``sigma = +1`` for a turn to the right and ``-1`` to the left (the turn
    sense, see below). The law makes ``e`` decay, ``s_dot = L u = -eta e``, and
    gives the yaw-rate command (``eta`` in 1/s)::

        r_cmd = -eta * L_psi^+ e = eta * sigma * Gamma * w(x, y)
        w(x, y) = fx^2 (1 + x^2)^2 / (fx^2 (1 + x^2)^2 + fy^2 x^2 y^2)   in (0, 1]

    (``L_psi^+ = L_psi^T / (L_psi^T L_psi)``). On the horizon (``y = 0``) ``w = 1``:
    the turn rate is ``eta * Gamma``. A target high or low and off-centre gets a
    slightly smaller rate because yawing also moves it vertically.

    The heading command ``psi_c`` (relative to the original course, positive
    right) integrates the rate, limited in rate and magnitude::

        psi_c[k] = clip(psi_c[k-1] + clip(r_cmd, +-rate_max) * dt, +-psi_max)

    and the avoidance waypoint lies at that commanded bearing from the original
    course (:func:`waypoint_ne`). Because the target's bearing moves away from
    ``lambda_d`` as the own-ship turns, ``Gamma`` and so the turn rate decay on
    their own: the turn stops once the target is near the image edge.

    **Turn and vertical sense.**
    - Turn against the side on which the intruder will pass, when its line-of-sight
      rate says which: a target drifting right (level-frame bearing rate
      significantly positive, ``|cos(e) a_dot| > pass_side_sigma`` times its
      one-sigma) passes on the right, since for straight-line motion the miss vector
      at closest approach is ``v_perp * tau``, along the drift; turning left then
      widens the miss, whereas turning away from its present side could cross its
      path. Otherwise (a rate too small to tell, a true collision course) turn away
      from the target's side of ``lambda_d``; a target within ``dead_ahead_deg`` of
      it is "dead ahead" and we turn right (rules of the air: aircraft approaching
      head-on both alter course to the right). The sense is latched for the whole
      conflict (no reversals), like TCAS.
    - Vertical: a target clearly above the horizon (elevation > ``vertical_deg``)
      makes a descent the better escape, one clearly below a climb; near co-altitude
      the avoider climbs when ``climb_when_level`` (the chapter's law is horizontal
      only; the vertical escape is our addition). Latched for the conflict.
    - Well-clear escape. The law's turn fades as the target nears the image edge: sized
      for a few hundred metres of miss, not well clear's 609.6 m (or 76.2 m vertical: at
      4 m/s through the climb lag ``tau``, ``w (T - tau (1 - exp(-T/tau)))`` = 40 m in
      11.5 s, too slow; :mod:`saa.sim.closedloop_wellclear`). The lateral offset from a
      head-on intruder's track grows at ``V sin(psi)``, fastest at 90 deg, so in the
      avoiding and holding phases ``|psi_c| >= min(rate_max t, escape_heading)``.
    - Clear of conflict (no acting alert) for ``hold_s`` seconds, and past the
      last predicted time of collision plus ``hold_past_ttc_s`` when the alerts
      gave one: the climb stops and the heading command returns to 0 at
      ``return_rate_dps``.
    """

    def __init__(self, cfg: AvoidConfig, camera: Camera) -> None:
        self.cfg = cfg
        self.camera = camera
        self._phi_max = math.radians(cfg.phi_max_deg)
        self._lambda_d = math.radians(cfg.lambda_d_deg)
        self._dead = math.radians(cfg.dead_ahead_deg)
        self._rate_max = math.radians(cfg.heading_rate_max_dps)
        self._psi_max = math.radians(cfg.heading_max_deg)
        self._ret_rate = math.radians(cfg.return_rate_dps)
        self._esc_max = math.radians(cfg.escape_heading_deg)
        self._vthr = math.radians(cfg.vertical_deg)
        self.reset()

    def reset(self) -> None:
        """Forget the conflict and the command: back on the original course."""
        self.phase = "idle"
        self.heading_cmd = 0.0  # radians, relative to the original course
        self.climb_cmd = 0.0
        self.turn_sense = 0
        self.vert_sense = 0
        self.track_id = -1
        self._last_t: float | None = None
        self._clear_since: float | None = None
        self._pass_time: float = -math.inf  # predicted time the threat has passed
        self._idle_since: float = -math.inf  # end of the last conflict
        self._last_senses = (0, 0)
        self._esc = 0.0  # the well-clear escape's heading floor (radians, in the turn sense)

    def _escape_floor(self, dt: float) -> None:
        """The well-clear escape: ``|psi_c| >= e``, ``e`` ramped to ``escape_heading`` at the rate limit."""
        if self._esc_max <= 0 or not self.turn_sense:
            return
        self._esc = min(self._esc + self._rate_max * dt, self._esc_max)
        if self.turn_sense * self.heading_cmd < self._esc:
            self.heading_cmd = self.turn_sense * self._esc

    def step(self, time_s: float, tracks: Sequence[Track], alerts: Sequence[Alert]) -> Command:
        """One frame: update the conflict state and return the command."""
        cfg = self.cfg
        dt = 0.0 if self._last_t is None else min(max(time_s - self._last_t, 0.0), cfg.max_dt_s)
        self._last_t = time_s
        threat = select_threat(tracks, alerts, act_on=cfg.act_on, coasting=cfg.act_on_coasting,
                               keep_id=self.track_id if self.phase == "avoiding" else None)
        gamma = 0.0
        if threat is not None:
            trk, alert = threat
            if self.turn_sense == 0:  # a new conflict: choose and latch the senses
                if self._last_senses[0] and time_s - self._idle_since <= cfg.sense_memory_s:
                    self.turn_sense, self.vert_sense = self._last_senses
                else:
                    ce = math.cos(trk.elevation) if math.isfinite(trk.elevation) else 1.0
                    self.turn_sense = turn_sense(trk.bearing, lambda_d=self._lambda_d, dead_ahead=self._dead,
                                                 drift=ce * trk.bearing_rate,
                                                 drift_std=ce * float(np.asarray(trk.rate_std).reshape(-1)[0]),
                                                 pass_sigma=cfg.pass_side_sigma)
                    self.vert_sense = (
                        vertical_sense(trk.elevation, threshold=self._vthr, climb_when_level=cfg.climb_when_level)
                        if cfg.climb_rate_mps > 0 else 0
                    )
            self.phase = "avoiding"
            self.track_id = trk.track_id
            self._clear_since = None
            if math.isfinite(alert.ttc_s) and 0 <= alert.ttc_s <= cfg.ttc_trust_s:
                self._pass_time = time_s + alert.ttc_s + cfg.hold_past_ttc_s
            gamma = float(error_function(trk.bearing, phi_max=self._phi_max, lambda_d=self._lambda_d,
                                         c=cfg.c_per_rad2))
            rate = yaw_rate_command(trk.bearing, trk.elevation, self.camera, gamma=gamma,
                                    sense=self.turn_sense, eta=cfg.eta_per_s)
            self.heading_cmd = limit_heading(self.heading_cmd, rate, dt, rate_max=self._rate_max,
                                             heading_max=self._psi_max)
            self._escape_floor(dt)
            self.climb_cmd = self.vert_sense * cfg.climb_rate_mps
            side = "right" if self.turn_sense > 0 else "left"
            reason = (f"{alert.level} on track {trk.track_id}: bearing {math.degrees(trk.bearing):+.1f} deg, "
                      f"turn {side}")
            if self.vert_sense:
                reason += ", climb" if self.vert_sense > 0 else ", descend"
        elif self.phase == "avoiding" or self.phase == "holding":
            if self._clear_since is None:
                self._clear_since = time_s
            if time_s - self._clear_since >= cfg.hold_s and time_s >= self._pass_time:
                self.phase = "returning"
                self.climb_cmd = 0.0
                self._esc = 0.0
                reason = "clear of conflict: returning to course"
            else:
                self.phase = "holding"
                self._escape_floor(dt)
                reason = f"clear of conflict: holding ({time_s - self._clear_since:.1f} s)"
        elif self.phase == "returning":
            reason = "returning to course"
        else:
            reason = ""
        if self.phase == "returning":
            self.heading_cmd = approach(self.heading_cmd, 0.0, self._ret_rate * dt)
            if self.heading_cmd == 0.0:
                self.phase = "idle"
                self._idle_since = time_s
                self._last_senses = (self.turn_sense, self.vert_sense)
                self.turn_sense = self.vert_sense = 0
                self.track_id = -1
                self._clear_since = None
                self._pass_time = -math.inf
                reason = "back on course"
        active = self.phase != "idle"
        return Command(
            active=active,
            heading_cmd_deg=math.degrees(self.heading_cmd),
            climb_cmd_mps=self.climb_cmd,
            track_id=self.track_id if active else -1,
            gamma=gamma,
            waypoint_bearing_deg=math.degrees(self.heading_cmd) if active else float("nan"),
            reason=reason,
        )


#: Suggested ``commands.csv`` columns (after ``frame,time_s``), from a :class:`Command`.
COMMAND_COLUMNS = ("heading_cmd_deg", "climb_cmd_mps", "active", "track_id", "gamma_deg",
                   "waypoint_bearing_deg", "reason")


def command_row(frame: int, time_s: float, cmd: Command) -> dict[str, object]:
    """One ``commands.csv`` row: ``frame,time_s,heading_cmd_deg,climb_cmd_mps,active,
    track_id,gamma_deg,waypoint_bearing_deg,reason``."""
    return {
        "frame": frame, "time_s": time_s, "heading_cmd_deg": cmd.heading_cmd_deg,
        "climb_cmd_mps": cmd.climb_cmd_mps, "active": int(cmd.active), "track_id": cmd.track_id,
        "gamma_deg": math.degrees(cmd.gamma), "waypoint_bearing_deg": cmd.waypoint_bearing_deg,
        "reason": cmd.reason,
    }
