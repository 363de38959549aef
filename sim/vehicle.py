"""Kinematic vehicle model that flies a MAVLink mission the way ArduPilot / PX4 navigation does.

Frame: a local east-north frame in metres around the vehicle's home (``tic3_mav.geo.LocalFrame``);
heading in radians counter-clockwise from east (the planner's convention); altitude in metres above home.
Time advances only through :meth:`VehicleModel.step` with a fixed ``dt_s``: the model is deterministic.

Motion: constant speed (the cruise speed, changed by ``DO_CHANGE_SPEED``), turn rate bounded by v/ρ (the
Dubins limit the planner assumes), exact arc integration inside a step. Lateral guidance is pure pursuit
on the leg polyline (a look-ahead point along the current and next legs, like L1 navigation); a waypoint is
reached inside its acceptance radius or when the vehicle passes the line through it perpendicular to the leg
(ArduPlane's "past the finish line" test), so a vehicle that cannot turn tightly never orbits a waypoint.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from enum import StrEnum

from sim.world import Wind, WindField
from tic3_mav.copter_timing import (
    COPTER_ACCEL_M_S2,
    COPTER_CLIMB_RATE_M_S,
    COPTER_CORNER_RADIUS_M,
    COPTER_JERK_M_S3,
    braking_speed_m_s,
    change_speed_at_m_s,
    corner_speed_m_s,
    deflection_rad,
    leg_peak_m_s,
)
from tic3_mav.geo import LocalFrame
from tic3_mav.mission import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    Mission,
    MissionItem,
    arduplane_stored_acceptance_m,
)

MAV_CMD_NAV_LOITER_TURNS = 18
MAV_CMD_NAV_LOITER_TO_ALT = 31
MAV_CMD_NAV_SPLINE_WAYPOINT = 82
MAV_CMD_NAV_DELAY = 93
MAV_CMD_DO_JUMP = 177
MAV_CMD_DO_LAND_START = 189
MAV_CMD_DO_SET_CAM_TRIGG_DIST = 206

#: Navigation commands the model flies (everything else in the 16..99 range is skipped as "unsupported").
NAV_COMMANDS = frozenset({
    MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_UNLIM, MAV_CMD_NAV_LOITER_TURNS, MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_LOITER_TO_ALT,
    MAV_CMD_NAV_SPLINE_WAYPOINT, MAV_CMD_NAV_DELAY,
})

KINDS = ("fixed_wing", "multirotor", "surface")
#: A commanded speed (DO_CHANGE_SPEED, parameters) is capped at this multiple of the cruise speed.
MAX_SPEED_FACTOR = 3.0


class FlightPhase(StrEnum):
    """What the vehicle is doing (the mock autopilot maps it to flight modes and MISSION_CURRENT states)."""

    IDLE = "idle"            # waiting for a mission start: on the ground / water, or staged in the air
    MISSION = "mission"      # executing mission items
    HOLD = "hold"            # loiter / hover / stop at a point (LOITER mode, mission paused or finished)
    RTL = "rtl"              # returning to home
    LAND = "land"            # descending to land at the current position
    LANDED = "landed"        # on the ground after a landing


@dataclass(frozen=True)
class VehicleSpec:
    """Everything the model needs to know about one vehicle (units in names, home in WGS84).

    ``initial_heading_rad`` is the heading (CCW from east) the vehicle has before the mission starts; a
    fixed wing starts in flight at ``altitude_m`` above home (it "arrives in flight" at the entry point),
    multirotors and surface vehicles start at rest at home. ``start_lat_deg``/``start_lon_deg`` put the
    vehicle somewhere else than home at boot (e.g. a plane arriving over its entry point).
    ``circle_before_start``: a fixed wing circles its start point (clockwise, loiter radius) until the
    mission starts, as a real plane waiting in the air does; otherwise it is held there ("staged"), which
    lets a replay start exactly at the entry pose.
    """

    name: str
    sysid: int
    kind: str
    home_lat_deg: float
    home_lon_deg: float
    home_alt_amsl_m: float = 0.0
    cruise_speed_m_s: float = 15.0
    turn_radius_m: float = 50.0
    altitude_m: float = 0.0
    initial_heading_rad: float = math.pi / 2
    firmware: str = "ardupilot"
    climb_rate_m_s: float = 3.0
    descent_rate_m_s: float = 1.5
    default_acceptance_radius_m: float | None = None
    lookahead_factor: float = 1.0
    start_lat_deg: float | None = None
    start_lon_deg: float | None = None
    circle_before_start: bool = False
    airborne_start: bool | None = None
    """True: boots in the air at ``altitude_m`` over its start point (a fixed wing arriving in flight, a multirotor
    hovering); False: on the ground / water at rest (a ground launch: a fixed wing then needs a NAV_TAKEOFF to
    move, as ArduPlane does); None: fixed wings in the air, the others on the ground."""
    speed_factor: float = 1.0
    accel_m_s2: float | None = None
    """A multirotor's horizontal acceleration limit (ArduCopter WPNAV_ACCEL; None: its default 2.5 m/s²): it speeds
    up and brakes at this rate and slows for corners (:mod:`tic3_mav.copter_timing`). Other kinds change speed
    at once."""
    corner_radius_m: float = COPTER_CORNER_RADIUS_M
    """ArduCopter WPNAV_RADIUS: how far from a waypoint the corner blend may pass (larger: faster corners)."""
    jerk_m_s3: float | None = None
    """A multirotor's jerk limit (ArduCopter WPNAV_JERK; None: its default 1 m/s³): its speed changes are S-curves."""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"vehicle {self.name!r}: kind {self.kind!r} is not one of {', '.join(KINDS)}")
        if self.firmware not in ("ardupilot", "px4"):
            raise ValueError(f"vehicle {self.name!r}: firmware {self.firmware!r} is not ardupilot or px4")
        if not (self.cruise_speed_m_s > 0 and self.turn_radius_m >= 0):
            raise ValueError(f"vehicle {self.name!r}: speed must be > 0 and turn radius >= 0")
        if not (math.isfinite(self.speed_factor) and self.speed_factor > 0):
            raise ValueError(f"vehicle {self.name!r}: speed factor must be > 0, got {self.speed_factor}")

    @property
    def acceptance_radius_m(self) -> float:
        """WP_RADIUS: the acceptance radius used when an item's param2 is 0."""
        if self.default_acceptance_radius_m is not None:
            return self.default_acceptance_radius_m
        if self.kind == "fixed_wing":
            return max(2.0 * self.cruise_speed_m_s, 0.5 * self.turn_radius_m, 30.0)
        return max(2.0, 0.5 * self.cruise_speed_m_s)

    @property
    def loiter_radius_m(self) -> float:
        return max(self.turn_radius_m, 2.0 * self.cruise_speed_m_s if self.kind == "fixed_wing" else 0.0, 1.0)


def spec_for_mission(mission: Mission, *, turn_radius_m: float | None = None,
                     heading_rad: float | None = None,
                     sysid: int | None = None) -> VehicleSpec:
    """The vehicle that would fly ``mission``: home, kind, firmware, speed, altitude from the mission.

    The initial heading (CCW from east) defaults to the bearing from home to the first positional item.
    """
    frame = LocalFrame.at(mission.home_lat_deg, mission.home_lon_deg)
    if heading_rad is None:
        heading_rad = math.pi / 2
        start = 1 if mission.firmware == "ardupilot" else 0
        pos = [it for it in mission.items[start:] if it.x or it.y]
        for a, b in itertools.pairwise(pos):
            ax, ay = frame.point_to_local(a.lat_deg, a.lon_deg)
            bx, by = frame.point_to_local(b.lat_deg, b.lon_deg)
            if math.hypot(bx - ax, by - ay) > 1.0:
                heading_rad = math.atan2(by - ay, bx - ax)
                break
    rho = turn_radius_m if turn_radius_m is not None else (
        max(mission.cruise_speed_m_s ** 2 / (9.80665 * math.tan(math.radians(30))), 10.0)
        if mission.kind == "fixed_wing" else 1.0)
    climb = COPTER_CLIMB_RATE_M_S if mission.kind == "multirotor" else VehicleSpec.climb_rate_m_s
    return VehicleSpec(name=mission.vehicle, sysid=mission.sysid if sysid is None else sysid, kind=mission.kind,
                       climb_rate_m_s=climb,
                       home_lat_deg=mission.home_lat_deg, home_lon_deg=mission.home_lon_deg,
                       home_alt_amsl_m=mission.home_alt_amsl_m, cruise_speed_m_s=mission.cruise_speed_m_s,
                       turn_radius_m=rho, altitude_m=mission.altitude_m, initial_heading_rad=heading_rad,
                       firmware=mission.firmware)


@dataclass
class VehicleState:
    """The mutable kinematic state (local metres around home, radians CCW from east, seconds)."""

    x_m: float = 0.0
    y_m: float = 0.0
    alt_m: float = 0.0
    heading_rad: float = 0.0
    speed_m_s: float = 0.0
    climb_m_s: float = 0.0
    turn_rate_rad_s: float = 0.0
    t_s: float = 0.0
    distance_m: float = 0.0
    course_rad: float = 0.0
    vx_m_s: float = 0.0
    vy_m_s: float = 0.0

    @property
    def ground_speed_m_s(self) -> float:
        return math.hypot(self.vx_m_s, self.vy_m_s)


@dataclass
class _Target:
    """The current navigation target: a point (local m) with the leg it ends."""

    x_m: float
    y_m: float
    alt_m: float
    from_x_m: float
    from_y_m: float
    accept_m: float
    seq: int
    exit_speed_m_s: float | None = None  # a multirotor's speed through this point (None: not known yet)
    # a multirotor's S-curve on this leg: the commanded speed it changes to (-1: not started), the speed it began
    # at and the seconds since
    profile_v_cmd_m_s: float = -1.0
    profile_v_in_m_s: float = 0.0
    profile_t_s: float = 0.0
    top_m_s: float = 0.0  # the leg's top speed (copter_timing.leg_peak_m_s)
    brake_t_s: float | None = None  # seconds since it began braking for the corner (None: not yet)
    brake_v0_m_s: float = 0.0


@dataclass
class MissionEvents:
    """What happened during one step: items reached, current item changes, mission complete."""

    reached: list[int] = field(default_factory=list)
    current_changed: bool = False
    completed: bool = False
    landed: bool = False
    photos: list[Photo] = field(default_factory=list)


@dataclass(frozen=True)
class Photo:
    """One camera shot: where the vehicle was (local metres around home, altitude above home, heading radians CCW
    from east) at simulated time ``t_s``."""

    t_s: float
    x_m: float
    y_m: float
    alt_m: float
    heading_rad: float


class VehicleModel:
    """One vehicle flying a mission list. Not thread-safe; the fleet thread owns it.

    ``wind``: a fixed wing flies air-relative (its heading and airspeed are what it controls; the wind adds
    to its ground velocity, so ground speed and turns over the ground change, and guidance steers the
    ground course, as ArduPlane's L1 controller does); multirotors and surface vehicles hold their ground
    velocity (ArduCopter's position controller, ArduRover) and are not drifted. ``spec.speed_factor``: the
    vehicle flies that multiple of every commanded speed (an airspeed-sensor error; 1.036 is what ArduPlane
    4.5.6 SITL flew for a commanded 30 m/s).
    """

    def __init__(self, spec: VehicleSpec, *, wind: Wind | None = None) -> None:
        self.spec = spec
        self.wind_field = WindField(wind, stream=spec.sysid) if (
            wind is not None and not wind.calm and spec.kind == "fixed_wing") else None
        self.frame = LocalFrame.at(spec.home_lat_deg, spec.home_lon_deg, alt_amsl_m=spec.home_alt_amsl_m)
        self.items: tuple[MissionItem, ...] = ()
        self._wgs84_cache: tuple[tuple[float, float], tuple[float, float]] | None = None
        self._local_cache: dict[tuple[int, int], tuple[float, float]] = {}
        self.reset()

    # ------------------------------------------------------------------------------------------ control
    def reset(self) -> None:
        """Back to the pre-flight state at home (used at boot and on reboot); keeps the mission list."""
        s = self.spec
        airborne = s.kind == "fixed_wing" if s.airborne_start is None else (s.airborne_start and s.kind != "surface")
        x0, y0 = (0.0, 0.0) if s.start_lat_deg is None or s.start_lon_deg is None else \
            self.frame.point_to_local(s.start_lat_deg, s.start_lon_deg)
        self.state = VehicleState(x0, y0, s.altitude_m if airborne else 0.0, s.initial_heading_rad, 0.0,
                                  course_rad=s.initial_heading_rad)
        self.phase = FlightPhase.IDLE
        self.camera_trigger_m = 0.0
        self._last_photo_xy: tuple[float, float] | None = None
        self._photos_pending: list[Photo] = []
        self.speed_setpoint_m_s = s.cruise_speed_m_s
        self.current_seq = self.first_seq
        self.mission_complete = False
        self._target: _Target | None = None
        self._hold_center: tuple[float, float] | None = None
        self._hold_radius_m: float | None = None
        self._hold_direction = -1
        self._hold_alt_m = self.state.alt_m
        self._loiter_started_s: float | None = None
        self._loiter_turned_rad = 0.0
        self._delay_until_s: float | None = None
        self._jump_counts: dict[int, int] = {}

    @property
    def first_seq(self) -> int:
        """First item flown: ArduPilot keeps home at seq 0 and starts at 1; PX4 starts at 0."""
        return 1 if self.spec.firmware == "ardupilot" else 0

    @property
    def on_ground(self) -> bool:
        """Standing on the ground (or the water) at rest."""
        return self.state.alt_m <= 0.05 and self.state.speed_m_s <= 0.0

    @property
    def airborne(self) -> bool:
        return self.state.alt_m > 0.05 or (self.spec.kind != "multirotor" and self.state.speed_m_s > 0)

    def set_mission(self, items: tuple[MissionItem, ...]) -> None:
        """Replace the mission list (an upload completed). A running mission restarts at its first item."""
        self.items = tuple(items)
        self.current_seq = self.first_seq
        self.mission_complete = False
        if self.phase == FlightPhase.MISSION:
            self._target = None

    def replace_mission(self, items: tuple[MissionItem, ...], *, current_seq: int, keep_target: bool) -> None:
        """A new mission list while flying: continue at ``current_seq`` (beyond the new list's end the mission is
        complete); ``keep_target`` keeps flying the navigation target already loaded until it is reached."""
        self.items = tuple(items)
        self._local_cache.clear()
        self.mission_complete = False
        self._jump_counts.clear()
        self.current_seq = max(current_seq, self.first_seq)
        if not keep_target or self._target is None or self._target.seq != self.current_seq:
            self._target = None
            self._loiter_started_s = None
            self._loiter_turned_rad = 0.0

    def start_mission(self, *, first_seq: int | None = None) -> bool:
        """Begin (or resume) executing the mission; False when there is nothing to fly."""
        if len(self.items) <= self.first_seq:
            return False
        if first_seq is not None and first_seq > 0:
            self.current_seq = min(first_seq, len(self.items) - 1)
        if self.mission_complete or self.current_seq >= len(self.items):
            self.current_seq = self.first_seq
            self.mission_complete = False
        self.phase = FlightPhase.MISSION
        self._target = None
        self._loiter_started_s = None
        self._loiter_turned_rad = 0.0
        return True

    def set_current(self, seq: int) -> bool:
        """MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT: continue at item ``seq``."""
        if not 0 <= seq < len(self.items):
            return False
        self.current_seq = max(seq, self.first_seq)
        self.mission_complete = False
        self._target = None
        return True

    def hold(self, *, center_xy_m: tuple[float, float] | None = None, radius_m: float | None = None,
             direction: int = -1, alt_m: float | None = None) -> None:
        """Loiter (fixed wing), hover (multirotor) or stop (surface): at the current position, or circling
        ``center_xy_m`` at ``radius_m`` (direction +1 counter-clockwise, -1 clockwise, the default) when given;
        at the current altitude, or climbing/descending to ``alt_m`` (m above home) when given."""
        self.phase = FlightPhase.HOLD
        self._hold_center = center_xy_m
        self._hold_radius_m = radius_m
        self._hold_direction = direction
        self._hold_alt_m = self.state.alt_m if alt_m is None else float(alt_m)

    def rtl(self) -> None:
        self.phase = FlightPhase.RTL
        self._hold_center = None

    def land(self) -> None:
        if self.spec.kind == "fixed_wing":
            # A fixed wing cannot land in place; it circles down at home as ArduPlane's QLAND-less RTL does.
            self.rtl()
            return
        self.phase = FlightPhase.LAND

    def disarm(self) -> None:
        """Motors off: the vehicle stops where it is (a fixed wing in the air stays "staged")."""
        self.phase = FlightPhase.IDLE if self.spec.kind == "fixed_wing" or not self.airborne else FlightPhase.LAND
        self.state.speed_m_s = 0.0
        self.state.turn_rate_rad_s = 0.0

    # -------------------------------------------------------------------------------------- position
    def position_wgs84(self) -> tuple[float, float]:
        """(lat_deg, lon_deg) of the vehicle (cached per position: several telemetry messages ask per step)."""
        key = (self.state.x_m, self.state.y_m)
        if self._wgs84_cache is None or self._wgs84_cache[0] != key:
            self._wgs84_cache = (key, self.frame.point_to_wgs84(*key))
        return self._wgs84_cache[1]

    def item_local(self, it: MissionItem) -> tuple[float, float, float]:
        """An item's position in the local frame (x_m, y_m, alt above home m); (0, 0) coordinates = here."""
        if it.x == 0 and it.y == 0:
            x, y = self.state.x_m, self.state.y_m
        else:
            xy = self._local_cache.get((it.x, it.y))
            if xy is None:
                xy = self._local_cache[(it.x, it.y)] = self.frame.point_to_local(it.x * 1e-7, it.y * 1e-7)
            x, y = xy
        alt = float(it.z)
        if not math.isfinite(alt):
            alt = self.state.alt_m  # NaN altitude: keep the current one
        elif it.frame in (MAV_FRAME_GLOBAL, 5):
            alt -= self.spec.home_alt_amsl_m
        if self.spec.kind == "surface":
            alt = 0.0
        return x, y, alt

    # ------------------------------------------------------------------------------------------- step
    def step(self, dt_s: float) -> MissionEvents:
        """Advance the model by ``dt_s`` seconds; returns what happened in the mission."""
        ev = MissionEvents()
        st = self.state
        if self.phase == FlightPhase.MISSION:
            self._mission_step(dt_s, ev)
        elif self.phase == FlightPhase.HOLD:
            self._hold_step(dt_s)
        elif self.phase == FlightPhase.RTL:
            self._rtl_step(dt_s)
        elif self.phase == FlightPhase.LAND:
            self._land_step(dt_s, ev)
        elif self.phase == FlightPhase.IDLE and self.spec.kind == "fixed_wing" and self.spec.circle_before_start:
            self._staging_orbit(dt_s)
        else:
            st.speed_m_s = 0.0
            st.turn_rate_rad_s = 0.0
            st.climb_m_s = 0.0
        self._integrate(dt_s)
        self._camera_step(ev)
        return ev

    # ---------------------------------------------------------------------------------------------- camera
    def set_camera_trigger(self, distance_m: float, *, shoot_now: bool = False) -> None:
        """DO_SET_CAM_TRIGG_DIST: fire every ``distance_m`` metres from here (0 stops); ``shoot_now`` (param3 = 1)
        takes one photo at once (ArduPilot AP_Mission_Commands.cpp: set_trigger_distance, take_picture)."""
        self.camera_trigger_m = max(float(distance_m), 0.0) if math.isfinite(distance_m) else 0.0
        self._last_photo_xy = (self.state.x_m, self.state.y_m) if self.camera_trigger_m > 0 else None
        if shoot_now:
            self._photos_pending.append(self._photo())

    def _photo(self) -> Photo:
        st = self.state
        return Photo(st.t_s, st.x_m, st.y_m, st.alt_m, st.heading_rad)

    def _camera_step(self, ev: MissionEvents) -> None:
        """Distance triggering as AP_Camera_Backend::update does it: a photo once the vehicle is ``trigger`` metres
        (straight line) from where the last one was taken."""
        if self.camera_trigger_m > 0:
            st = self.state
            if self._last_photo_xy is None:
                self._last_photo_xy = (st.x_m, st.y_m)
            elif math.hypot(st.x_m - self._last_photo_xy[0], st.y_m - self._last_photo_xy[1]) >= self.camera_trigger_m:
                self._photos_pending.append(self._photo())
                self._last_photo_xy = (st.x_m, st.y_m)
        if self._photos_pending:
            ev.photos.extend(self._photos_pending)
            self._photos_pending.clear()

    def _integrate(self, dt_s: float) -> None:
        st = self.state
        v, w = st.speed_m_s * self.spec.speed_factor, st.turn_rate_rad_s
        th = st.heading_rad
        x0, y0 = st.x_m, st.y_m
        if abs(w) > 1e-9 and v > 0:
            th2 = th + w * dt_s
            r = v / w
            st.x_m += r * (math.sin(th2) - math.sin(th))
            st.y_m -= r * (math.cos(th2) - math.cos(th))
        else:
            th2 = th + w * dt_s
            st.x_m += v * dt_s * math.cos(th)
            st.y_m += v * dt_s * math.sin(th)
        st.vx_m_s, st.vy_m_s = v * math.cos(th2), v * math.sin(th2)
        if self.wind_field is not None and v > 0:
            wx, wy = self.wind_field.step(dt_s)
            st.x_m += wx * dt_s
            st.y_m += wy * dt_s
            st.vx_m_s += wx
            st.vy_m_s += wy
        st.heading_rad = math.remainder(th2, 2 * math.pi)
        st.course_rad = math.atan2(st.vy_m_s, st.vx_m_s) if v > 0 and self.wind_field is not None else \
            st.heading_rad
        st.alt_m = max(0.0, st.alt_m + st.climb_m_s * dt_s)
        st.t_s += dt_s
        st.distance_m += v * dt_s if self.wind_field is None else math.hypot(st.x_m - x0, st.y_m - y0)

    # ---------------------------------------------------------------------------------- guidance laws
    @property
    def _max_turn_rate(self) -> float:
        v = max(self.state.speed_m_s * self.spec.speed_factor, 1e-6)
        if self.spec.turn_radius_m <= 0:
            return math.radians(90.0)
        return v / self.spec.turn_radius_m

    @property
    def _lookahead_m(self) -> float:
        """Pure-pursuit look-ahead: half a turn radius (a ρ-radius arc is then flown ~0.13 ρ inside),
        at least half a second of travel."""
        s = self.spec
        return max(0.5 * s.lookahead_factor * s.turn_radius_m, 0.5 * self.speed_setpoint_m_s, 1.0)

    def _steer_to_heading(self, desired_rad: float, dt_s: float) -> None:
        st = self.state
        err = math.remainder(desired_rad - st.course_rad, 2 * math.pi)  # the ground course (= heading in calm air)
        if self.spec.kind == "multirotor":
            # A multirotor moves in any direction: it turns on the spot (no turn-radius limit), as ArduCopter and
            # PX4 fly straight lines between waypoints (in wind it crabs so that its ground course is the leg's).
            st.heading_rad = math.remainder(st.heading_rad + err, 2 * math.pi)
            st.turn_rate_rad_s = 0.0
            return
        v = max(st.speed_m_s, 1e-6)
        # Pure pursuit: curvature 2 sin(η)/L; a turn rate that would overshoot the error in one step is cut.
        w = 2.0 * v * math.sin(err) / self._lookahead_m
        if abs(err) > math.pi / 2:
            w = math.copysign(self._max_turn_rate, err)
        w = max(-abs(err) / dt_s, min(abs(err) / dt_s, w))
        lim = self._max_turn_rate
        st.turn_rate_rad_s = max(-lim, min(lim, w))

    def _climb_to(self, alt_m: float, dt_s: float) -> None:
        st = self.state
        d = alt_m - st.alt_m
        rate = self.spec.climb_rate_m_s if d > 0 else self.spec.descent_rate_m_s
        st.climb_m_s = max(-rate, min(rate, d / dt_s))

    def _pursue_leg(self, tgt: _Target, dt_s: float) -> None:
        """Pure pursuit on the polyline from the leg start through the target and the next waypoints."""
        st = self.state
        pts = [(tgt.from_x_m, tgt.from_y_m), (tgt.x_m, tgt.y_m)]
        if self.spec.kind != "multirotor":  # an aircraft that must turn looks past the waypoint into the next leg
            pts += self._upcoming_points(tgt.seq, 3)
        L = self._lookahead_m
        # Project onto the first leg, then walk L metres forward along the polyline.
        ax, ay = pts[0]
        bx, by = pts[1]
        lx, ly = bx - ax, by - ay
        leg = math.hypot(lx, ly)
        if leg < 1e-6:
            aim = (bx, by)
        else:
            ux, uy = lx / leg, ly / leg
            s = (st.x_m - ax) * ux + (st.y_m - ay) * uy
            cross = abs((st.x_m - ax) * uy - (st.y_m - ay) * ux)
            ahead = math.sqrt(max(L * L - cross * cross, 0.0)) if cross < L else 0.0
            aim = _walk(pts, max(s, 0.0) + ahead)
        desired = math.atan2(aim[1] - st.y_m, aim[0] - st.x_m)
        self._steer_to_heading(desired, dt_s)

    def _upcoming_points(self, seq: int, n: int) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        k = seq + 1
        while k < len(self.items) and len(out) < n:
            it = self.items[k]
            if it.command in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_SPLINE_WAYPOINT) and it.param1 <= 0:
                x, y, _ = self.item_local(it)
                out.append((x, y))
            elif it.command in NAV_COMMANDS:
                if it.command in (MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_LAND, MAV_CMD_NAV_LOITER_TURNS,
                                  MAV_CMD_NAV_LOITER_UNLIM, MAV_CMD_NAV_LOITER_TO_ALT):
                    x, y, _ = self.item_local(it)
                    out.append((x, y))
                break
            k += 1
        return out

    def _orbit(self, cx: float, cy: float, radius_m: float, direction: int, dt_s: float) -> float:
        """Circle (cx, cy) at ``radius_m`` (direction +1 CCW, -1 CW); returns the heading change rate used."""
        st = self.state
        dx, dy = st.x_m - cx, st.y_m - cy
        d = math.hypot(dx, dy)
        if d < 1e-6:
            dx, dy, d = math.cos(st.heading_rad - direction * math.pi / 2), 0.0, 1.0
        radial = math.atan2(dy, dx)
        tangent = radial + direction * math.pi / 2
        correction = math.atan2(d - radius_m, max(0.5 * radius_m, 1.0))
        desired = tangent + direction * correction
        ff = direction * st.speed_m_s / max(radius_m, 1e-6) if abs(d - radius_m) < 0.5 * radius_m else 0.0
        err = math.remainder(desired - st.course_rad, 2 * math.pi)
        lim = self._max_turn_rate
        w = ff + 2.0 * max(st.speed_m_s, 1e-6) * math.sin(err) / max(radius_m, 1.0)
        if abs(err) > math.pi / 2:
            w = math.copysign(lim, err)
        st.turn_rate_rad_s = max(-lim, min(lim, w))
        return st.turn_rate_rad_s

    def _hold_here(self, dt_s: float) -> None:
        """Hover / stop / circle at the hold point."""
        st = self.state
        if self._hold_center is None:
            self._hold_center = (st.x_m, st.y_m)
            if self.spec.kind == "fixed_wing":
                r = self.spec.loiter_radius_m
                # Circle clockwise (the autopilots' default), the centre one radius right of the current track.
                self._hold_center = (st.x_m + r * math.sin(st.heading_rad), st.y_m - r * math.cos(st.heading_rad))
                self._hold_direction = -1
        if self.spec.kind == "fixed_wing":
            st.speed_m_s = self.speed_setpoint_m_s
            r = self._hold_radius_m if self._hold_radius_m is not None else self.spec.loiter_radius_m
            self._orbit(*self._hold_center, r, self._hold_direction, dt_s)
        else:
            st.speed_m_s = 0.0
            st.turn_rate_rad_s = 0.0
        self._climb_to(self._hold_alt_m, dt_s)

    def _staging_orbit(self, dt_s: float) -> None:
        """Circle the start point at cruise speed until the mission starts (see ``circle_before_start``)."""
        s = self.spec
        x0, y0 = (0.0, 0.0) if s.start_lat_deg is None or s.start_lon_deg is None else \
            self.frame.point_to_local(s.start_lat_deg, s.start_lon_deg)
        r = s.loiter_radius_m
        self.state.speed_m_s = self.speed_setpoint_m_s
        # centre one radius right of the start pose, so the circle passes through the entry point
        cx, cy = x0 + r * math.sin(s.initial_heading_rad), y0 - r * math.cos(s.initial_heading_rad)
        self._orbit(cx, cy, r, -1, dt_s)
        self.state.climb_m_s = 0.0

    def _hold_step(self, dt_s: float) -> None:
        self._hold_here(dt_s)

    def _rtl_step(self, dt_s: float) -> None:
        st = self.state
        st.speed_m_s = self.speed_setpoint_m_s
        d = math.hypot(st.x_m, st.y_m)
        if self.spec.kind == "fixed_wing":
            if d > 2 * self.spec.loiter_radius_m:
                self._steer_to_heading(math.atan2(-st.y_m, -st.x_m), dt_s)
            else:
                self._orbit(0.0, 0.0, self.spec.loiter_radius_m, -1, dt_s)
            self._climb_to(max(self.spec.altitude_m, 30.0 if self.airborne else 0.0), dt_s)
            return
        if d <= max(1.0, st.speed_m_s * dt_s):
            st.speed_m_s = 0.0
            st.turn_rate_rad_s = 0.0
            st.x_m = st.y_m = 0.0
            if self.spec.kind == "multirotor":
                self.phase = FlightPhase.LAND
            else:
                self.phase = FlightPhase.HOLD
                self._hold_center = (0.0, 0.0)
            return
        st.speed_m_s = min(st.speed_m_s, d / dt_s)
        self._steer_to_heading(math.atan2(-st.y_m, -st.x_m), dt_s)

    def _land_step(self, dt_s: float, ev: MissionEvents) -> None:
        st = self.state
        st.speed_m_s = 0.0
        st.turn_rate_rad_s = 0.0
        self._climb_to(0.0, dt_s)
        if st.alt_m + st.climb_m_s * dt_s <= 0.01:
            st.climb_m_s = -st.alt_m / dt_s
            self.phase = FlightPhase.LANDED
            ev.landed = True

    # -------------------------------------------------------------------------------- mission logic
    def _advance(self, ev: MissionEvents, *, reached: bool = True) -> None:
        if reached:
            ev.reached.append(self.current_seq)
        self.current_seq += 1
        ev.current_changed = True
        self._target = None
        self._loiter_started_s = None
        self._loiter_turned_rad = 0.0
        self._delay_until_s = None

    def _complete(self, ev: MissionEvents, *, orbit: tuple[float, float, float, int] | None = None) -> None:
        """The last item is done: report completion and hold (or stay landed); ``orbit`` (x, y, radius,
        direction) keeps a fixed wing on the circle it was loitering on."""
        self.mission_complete = True
        ev.completed = True
        self.current_seq = len(self.items) - 1
        if self.phase == FlightPhase.MISSION:
            if orbit is not None:
                self.hold(center_xy_m=(orbit[0], orbit[1]), radius_m=orbit[2], direction=orbit[3])
            else:
                self.hold()

    def _mission_step(self, dt_s: float, ev: MissionEvents) -> None:
        st = self.state
        # Non-navigation items (DO_*) and unknown navigation items complete instantly, several per step.
        for _ in range(len(self.items) + 1):
            if self.current_seq >= len(self.items):
                self._complete(ev)
                self._hold_here(dt_s)
                return
            it = self.items[self.current_seq]
            if it.command in NAV_COMMANDS:
                break
            if it.command == MAV_CMD_DO_SET_CAM_TRIGG_DIST:
                self.set_camera_trigger(float(it.param1), shoot_now=it.param3 == 1.0)
            if it.command == MAV_CMD_DO_CHANGE_SPEED and math.isfinite(it.param2) and it.param2 > 0:
                self.speed_setpoint_m_s = min(float(it.param2), MAX_SPEED_FACTOR * self.spec.cruise_speed_m_s)
            if it.command == MAV_CMD_DO_JUMP and it.autocontinue:
                n = self._jump_counts.get(self.current_seq, 0)
                repeat = it.param2 if math.isfinite(it.param2) else (-1.0 if it.param2 > 0 else 0.0)
                if math.isfinite(it.param1) and (repeat < 0 or n < int(repeat)):
                    self._jump_counts[self.current_seq] = n + 1
                    self.current_seq = max(int(it.param1), self.first_seq)
                    ev.current_changed = True
                    continue
            last = self.current_seq == len(self.items) - 1
            self._advance(ev, reached=last)
            if last:
                self._complete(ev)
                self._hold_here(dt_s)
                return
        it = self.items[self.current_seq]
        cmd = it.command
        if self.spec.kind == "fixed_wing" and self.on_ground and cmd != MAV_CMD_NAV_TAKEOFF:
            # ArduPlane 4.5 servos.cpp Plane::suppress_throttle: in AUTO outside a take-off the throttle stays
            # suppressed until the plane is 10 m above home or moves at 5 m/s (GPS): standing still, it never moves.
            st.speed_m_s = 0.0
            st.turn_rate_rad_s = 0.0
            st.climb_m_s = 0.0
            return
        if cmd == MAV_CMD_NAV_TAKEOFF:
            self._takeoff_step(it, dt_s, ev)
        elif cmd == MAV_CMD_NAV_LAND:
            self._mission_land_step(it, dt_s, ev)
        elif cmd == MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._mission_rtl_step(it, dt_s, ev)
        elif cmd in (MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_LOITER_TURNS, MAV_CMD_NAV_LOITER_UNLIM,
                     MAV_CMD_NAV_LOITER_TO_ALT):
            self._loiter_step(it, dt_s, ev)
        elif cmd == MAV_CMD_NAV_DELAY:
            st.speed_m_s = self.speed_setpoint_m_s if self.spec.kind == "fixed_wing" else 0.0
            if self._delay_until_s is None:
                self._delay_until_s = st.t_s + max(float(it.param1), 0.0)
            self._hold_here(dt_s)
            if st.t_s >= self._delay_until_s:
                self._finish_item(ev)
        else:
            self._waypoint_step(it, dt_s, ev)

    def _finish_item(self, ev: MissionEvents) -> None:
        last = self.current_seq >= len(self.items) - 1
        self._advance(ev)
        if last:
            self._complete(ev)

    def _make_target(self, it: MissionItem, accept_m: float) -> _Target:
        x, y, alt = self.item_local(it)
        st = self.state
        return _Target(x, y, alt, st.x_m, st.y_m, accept_m, self.current_seq)

    def _waypoint_step(self, it: MissionItem, dt_s: float, ev: MissionEvents) -> None:
        st = self.state
        if self._target is None or self._target.seq != self.current_seq:
            prev = self._previous_point()
            self._target = self._make_target(it, self._acceptance_m(it))
            if prev is not None:
                self._target.from_x_m, self._target.from_y_m = prev
        tgt = self._target
        hold_s = float(it.param1) if self.spec.kind != "fixed_wing" else 0.0
        if self._loiter_started_s is not None:  # holding at the waypoint (multirotor / boat)
            st.speed_m_s = 0.0
            st.turn_rate_rad_s = 0.0
            if st.t_s - self._loiter_started_s >= hold_s:
                self._finish_item(ev)
            return
        v_before = st.speed_m_s
        st.speed_m_s = self.speed_setpoint_m_s
        self._climb_to(tgt.alt_m, dt_s)
        dist = math.hypot(tgt.x_m - st.x_m, tgt.y_m - st.y_m)
        if self.spec.kind == "multirotor":
            st.speed_m_s = self._copter_speed(tgt, dist, v_before, dt_s, stop=hold_s > 0)
        if self.spec.kind != "fixed_wing" and hold_s > 0:
            # Vehicles that stop at a waypoint slow down to land exactly on it.
            st.speed_m_s = min(st.speed_m_s, dist / dt_s)
        if dist <= tgt.accept_m or self._passed(tgt):
            if hold_s > 0:
                self._loiter_started_s = st.t_s
                return
            self._finish_item(ev)
            if not self.mission_complete:
                self._mission_step_continue(dt_s, ev)
            return
        self._pursue_leg(tgt, dt_s)

    @property
    def _accel_m_s2(self) -> float:
        return COPTER_ACCEL_M_S2 if self.spec.accel_m_s2 is None else max(self.spec.accel_m_s2, 1e-3)

    @property
    def _jerk_m_s3(self) -> float:
        return COPTER_JERK_M_S3 if self.spec.jerk_m_s3 is None else max(self.spec.jerk_m_s3, 1e-3)

    def _copter_speed(self, tgt: _Target, dist_m: float, v_before_m_s: float, dt_s: float, *, stop: bool) -> float:
        """A multirotor's speed this step on the leg to ``tgt``: ArduCopter's S-curve leg
        (:mod:`tic3_mav.copter_timing`): from the speed it entered the leg at up to the commanded one (by time since
        the leg began), and, from where the distance left asks for it, down to its corner speed at ``tgt`` (0 where
        it stops; by time since the braking began), every change jerk-limited (WPNAV_JERK) at most at WPNAV_ACCEL."""
        if tgt.exit_speed_m_s is None:
            tgt.exit_speed_m_s = 0.0 if stop else self._corner_speed_after(tgt)
        a, j = self._accel_m_s2, self._jerk_m_s3
        kw = {"accel_m_s2": a, "jerk_m_s3": j}
        if tgt.profile_v_cmd_m_s != self.speed_setpoint_m_s:  # a new leg, or a new commanded speed: start here
            tgt.profile_v_cmd_m_s, tgt.profile_v_in_m_s, tgt.profile_t_s = (self.speed_setpoint_m_s,
                                                                            max(v_before_m_s, 0.0), 0.0)
            tgt.top_m_s = max(self._leg_top_m_s(tgt), min(v_before_m_s, self.speed_setpoint_m_s))
            tgt.brake_t_s = None
        v_cmd = tgt.top_m_s
        v_out = min(tgt.exit_speed_m_s, v_cmd)
        t_mid = tgt.profile_t_s + 0.5 * dt_s
        tgt.profile_t_s += dt_s
        if tgt.brake_t_s is None:
            v = change_speed_at_m_s(t_mid, tgt.profile_v_in_m_s, v_cmd, **kw)
            left = max(dist_m - tgt.accept_m - 0.5 * v * dt_s, 0.0)
            if v_out < v_before_m_s and braking_speed_m_s(left, v_out, **kw) <= v_before_m_s:
                tgt.brake_t_s, tgt.brake_v0_m_s = 0.0, v_before_m_s  # brake from here, exactly in time
        if tgt.brake_t_s is not None:
            v = change_speed_at_m_s(tgt.brake_t_s + 0.5 * dt_s, tgt.brake_v0_m_s, v_out, **kw)
            tgt.brake_t_s += dt_s
        return max(min(v, v_cmd), min(0.5 * a * dt_s, v_cmd))  # never stalls short of the point

    def _corner_speed_after(self, tgt: _Target) -> float:
        """The speed a multirotor passes ``tgt`` at: its corner speed when the next navigation item is a plain
        waypoint (no delay), else 0 (it stops: a landing, a loiter, a delay, the mission's end)."""
        k = tgt.seq + 1
        while k < len(self.items) and self.items[k].command not in NAV_COMMANDS:
            k += 1
        if k >= len(self.items):
            return 0.0
        nxt = self.items[k]
        if nxt.command != MAV_CMD_NAV_WAYPOINT or (nxt.x == 0 and nxt.y == 0):
            return 0.0
        nx, ny, _ = self.item_local(nxt)
        theta = deflection_rad((tgt.from_x_m, tgt.from_y_m), (tgt.x_m, tgt.y_m), (nx, ny))
        kw = {"accel_m_s2": self._accel_m_s2, "jerk_m_s3": self._jerk_m_s3}
        top = min(self._leg_top_m_s(tgt), leg_peak_m_s(math.hypot(nx - tgt.x_m, ny - tgt.y_m), self.speed_setpoint_m_s,
                                                       **kw))
        return corner_speed_m_s(theta, top, radius_m=self.spec.corner_radius_m, **kw)

    def _leg_top_m_s(self, tgt: _Target) -> float:
        """The top speed of the leg to ``tgt``: the commanded speed, or less on a leg too short for it (ArduCopter
        plans each leg as an S-curve from rest to rest: :func:`tic3_mav.copter_timing.leg_peak_m_s`)."""
        return leg_peak_m_s(math.hypot(tgt.x_m - tgt.from_x_m, tgt.y_m - tgt.from_y_m), self.speed_setpoint_m_s,
                            accel_m_s2=self._accel_m_s2, jerk_m_s3=self._jerk_m_s3)

    def _mission_step_continue(self, dt_s: float, ev: MissionEvents) -> None:
        """Steer towards the next target in the same step (no step wasted on a switch)."""
        if self.current_seq < len(self.items) and self.items[self.current_seq].command == MAV_CMD_NAV_WAYPOINT:
            nxt = self.items[self.current_seq]
            accept = self._acceptance_m(nxt)
            prev = self._previous_point()
            self._target = self._make_target(nxt, accept)
            if prev is not None:
                self._target.from_x_m, self._target.from_y_m = prev
            st = self.state
            if math.hypot(self._target.x_m - st.x_m, self._target.y_m - st.y_m) > accept:
                self._pursue_leg(self._target, dt_s)

    def _acceptance_m(self, it: MissionItem) -> float:
        """A NAV_WAYPOINT's acceptance radius: param2 when > 0, else WP_RADIUS. ArduPlane stores param2 in one
        byte (AP_Mission.cpp: ``acp = MIN(0xFF, param2)``), so it accepts at most 255 m."""
        if not (math.isfinite(it.param2) and it.param2 > 0):
            return self.spec.acceptance_radius_m
        if self.spec.firmware == "ardupilot" and self.spec.kind == "fixed_wing":
            return arduplane_stored_acceptance_m(it.param2)
        return float(it.param2)

    def _previous_point(self) -> tuple[float, float] | None:
        """The position of the previous navigation item with coordinates (the start of the current leg)."""
        k = self.current_seq - 1
        while k >= self.first_seq:
            it = self.items[k]
            if it.command in NAV_COMMANDS and not (it.x == 0 and it.y == 0):
                x, y, _ = self.item_local(it)
                return x, y
            k -= 1
        return None

    def _passed(self, tgt: _Target) -> bool:
        st = self.state
        lx, ly = tgt.x_m - tgt.from_x_m, tgt.y_m - tgt.from_y_m
        leg = math.hypot(lx, ly)
        if leg < 1e-6:
            return False
        return ((st.x_m - tgt.from_x_m) * lx + (st.y_m - tgt.from_y_m) * ly) / leg >= leg

    def _takeoff_step(self, it: MissionItem, dt_s: float, ev: MissionEvents) -> None:
        st = self.state
        _, _, alt = self.item_local(it)
        alt = max(alt, 1.0) if self.spec.kind == "multirotor" else alt
        if self.spec.kind == "multirotor":
            st.speed_m_s = 0.0
            st.turn_rate_rad_s = 0.0
        else:
            st.speed_m_s = self.speed_setpoint_m_s
            st.turn_rate_rad_s = 0.0
        self._climb_to(alt, dt_s)
        if self.spec.kind == "surface" or st.alt_m >= alt - 0.5:
            self._finish_item(ev)

    def _mission_land_step(self, it: MissionItem, dt_s: float, ev: MissionEvents) -> None:
        st = self.state
        if self._target is None or self._target.seq != self.current_seq:
            prev = self._previous_point()
            self._target = self._make_target(it, max(1.0, self.spec.acceptance_radius_m * 0.25))
            if prev is not None:
                self._target.from_x_m, self._target.from_y_m = prev
        tgt = self._target
        dist = math.hypot(tgt.x_m - st.x_m, tgt.y_m - st.y_m)
        if self.spec.kind == "fixed_wing":
            # Approach the landing point, then circle down over it.
            st.speed_m_s = self.speed_setpoint_m_s
            if dist > self.spec.loiter_radius_m * 1.5:
                self._pursue_leg(tgt, dt_s)
            else:
                self._orbit(tgt.x_m, tgt.y_m, self.spec.loiter_radius_m, -1, dt_s)
                self._climb_to(0.0, dt_s)
            if st.alt_m + st.climb_m_s * dt_s <= 0.01 and dist <= self.spec.loiter_radius_m * 1.5:
                st.climb_m_s = -st.alt_m / dt_s
                st.speed_m_s = 0.0
                self.phase = FlightPhase.LANDED
                self._finish_item(ev)
                ev.landed = True
            return
        if dist > 0.5:
            st.speed_m_s = min(self.speed_setpoint_m_s, dist / dt_s)
            self._steer_to_heading(math.atan2(tgt.y_m - st.y_m, tgt.x_m - st.x_m), dt_s)
            if self.spec.turn_radius_m <= 0 or self.spec.kind == "multirotor":
                st.heading_rad = math.atan2(tgt.y_m - st.y_m, tgt.x_m - st.x_m)
                st.turn_rate_rad_s = 0.0
            st.climb_m_s = 0.0
            return
        st.speed_m_s = 0.0
        st.turn_rate_rad_s = 0.0
        self._climb_to(0.0, dt_s)
        if st.alt_m + st.climb_m_s * dt_s <= 0.01:
            st.climb_m_s = -st.alt_m / dt_s
            self.phase = FlightPhase.LANDED
            self._finish_item(ev)
            ev.landed = True

    def _mission_rtl_step(self, it: MissionItem, dt_s: float, ev: MissionEvents) -> None:
        """RTL as a mission item: fly home; the item (and the mission) completes on arrival."""
        st = self.state
        d = math.hypot(st.x_m, st.y_m)
        if d <= max(self.spec.acceptance_radius_m, st.speed_m_s * dt_s):
            self._finish_item(ev)
            self.phase = FlightPhase.RTL  # keep going home: land (multirotor), circle (plane), stop (boat)
            return
        st.speed_m_s = self.speed_setpoint_m_s
        self._steer_to_heading(math.atan2(-st.y_m, -st.x_m), dt_s)
        self._climb_to(max(self.spec.altitude_m, st.alt_m), dt_s)

    def _loiter_step(self, it: MissionItem, dt_s: float, ev: MissionEvents) -> None:
        st = self.state
        cmd = it.command
        if self._target is None or self._target.seq != self.current_seq:
            prev = self._previous_point()
            self._target = self._make_target(it, self.spec.acceptance_radius_m)
            if prev is not None:
                self._target.from_x_m, self._target.from_y_m = prev
        tgt = self._target
        radius_param = float(it.param2 if cmd == MAV_CMD_NAV_LOITER_TO_ALT else it.param3)
        if not math.isfinite(radius_param):
            radius_param = 0.0
        # MAVLink: a positive radius loiters clockwise, a negative one counter-clockwise (0: clockwise, the
        # autopilots' default). Our direction is +1 counter-clockwise, -1 clockwise.
        direction = 1 if radius_param < 0 else -1
        radius = max(abs(radius_param), self.spec.loiter_radius_m if self.spec.kind == "fixed_wing" else 0.0)
        st.speed_m_s = self.speed_setpoint_m_s
        self._climb_to(tgt.alt_m, dt_s)
        dist = math.hypot(tgt.x_m - st.x_m, tgt.y_m - st.y_m)
        if self._loiter_started_s is None:
            arrive = max(radius, tgt.accept_m) if self.spec.kind == "fixed_wing" else max(tgt.accept_m, 0.5)
            if dist <= arrive or (self.spec.kind == "fixed_wing" and self._passed(tgt) and dist <= 2 * radius):
                self._loiter_started_s = st.t_s
                self._loiter_turned_rad = 0.0
            else:
                if self.spec.kind == "fixed_wing":
                    self._pursue_leg(tgt, dt_s)
                else:
                    st.speed_m_s = min(st.speed_m_s, dist / dt_s)
                    st.heading_rad = math.atan2(tgt.y_m - st.y_m, tgt.x_m - st.x_m)
                    st.turn_rate_rad_s = 0.0
                return
        # Loitering.
        if self.spec.kind == "fixed_wing" or radius > 0:
            self._loiter_turned_rad += abs(self._orbit(tgt.x_m, tgt.y_m, max(radius, 1.0), direction, dt_s)) * dt_s
        else:
            st.speed_m_s = 0.0
            st.turn_rate_rad_s = 0.0
        done = False
        if cmd == MAV_CMD_NAV_LOITER_TIME:
            done = st.t_s - self._loiter_started_s >= float(it.param1)
        elif cmd == MAV_CMD_NAV_LOITER_TURNS:
            done = self._loiter_turned_rad >= 2 * math.pi * float(it.param1)
        elif cmd == MAV_CMD_NAV_LOITER_TO_ALT:
            done = abs(st.alt_m - tgt.alt_m) < 0.5
        elif cmd == MAV_CMD_NAV_LOITER_UNLIM and self.current_seq == len(self.items) - 1:
            # A final "loiter forever" is where the mission ends: report it reached, keep circling.
            ev.reached.append(self.current_seq)
            ev.current_changed = True
            self._complete(ev, orbit=(tgt.x_m, tgt.y_m, max(radius, 1.0), direction))
            return
        if done:
            self._finish_item(ev)


def _walk(pts: list[tuple[float, float]], s: float) -> tuple[float, float]:
    """The point ``s`` metres along the polyline ``pts`` (clamped to its end)."""
    for (ax, ay), (bx, by) in itertools.pairwise(pts):
        seg = math.hypot(bx - ax, by - ay)
        if s <= seg and seg > 0:
            f = s / seg
            return ax + f * (bx - ax), ay + f * (by - ay)
        s -= seg
    return pts[-1]
