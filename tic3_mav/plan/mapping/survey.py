"""Survey geometry of one camera vehicle: lane spacing, trigger distance and how far lanes reach past the ground.

Frame: a lane's own axes, metres: u along the lane (the flight direction), w across it. The camera is mounted
landscape (QGroundControl's default): the image width lies across track, so the ground footprint is
``ground_width_m`` (across, W) by ``ground_height_m`` (along, H).

A point of the ground is *mapped at the requested overlaps* when it lies in the photos of at least
``n_side`` lanes, with at least ``n_front`` photos of each of them: with lanes every ``d = W·(1 - side)``
and photos every ``D = H·(1 - front)`` that is what a regular grid gives every inner point
(``n_side = ⌊1/(1 - side)⌋``, ``n_front = ⌊1/(1 - front)⌋``). At the edge of the ground that takes lanes
and photos beyond it: the first lane lies ``cross_extension_m`` beyond the ground's side and a lane's photos
start ``along_extension_m`` before the ground (negative: inside it). Both are computed here, once, from the
camera and the overlaps.
"""

from __future__ import annotations

from dataclasses import dataclass

from tic3_mav.overlap import whole_count
from tic3_mav.problem import CameraFootprint, Problem, Vehicle, VehicleKind

#: The planned lane spacing and trigger distance are this much tighter than the requested overlaps give, so
#: that a flown track a little off its lane, or a photo a little late, still meets the request.
SPACING_MARGIN = 0.03
TRIGGER_MARGIN = 0.05
#: QGroundControl's default turnaround distances (TransectStyle.SettingsGroup.json): multirotor, others.
QGC_TURNAROUND_MULTIROTOR_M = 10.0
QGC_TURNAROUND_M = 30.0


@dataclass(frozen=True)
class SurveyGeometry:
    """How one camera vehicle surveys: spacings (m), the counts each point needs, extensions (m)."""

    vehicle: str
    width_m: float  # ground footprint across track (W)
    height_m: float  # ground footprint along track (H)
    side_overlap: float
    front_overlap: float
    spacing_m: float  # distance between lanes (d), with SPACING_MARGIN
    trigger_m: float  # distance between photos (D), with TRIGGER_MARGIN
    turnaround_m: float  # straight run-in before and run-out after each lane's photo run
    turn_radius_m: float
    speed_m_s: float
    gsd_cm_px: float

    @property
    def n_side(self) -> int:
        return whole_count(self.side_overlap)

    @property
    def n_front(self) -> int:
        return whole_count(self.front_overlap)

    @property
    def edge_margin_m(self) -> float:
        """Slack (m) kept beyond the exact reach at the ground's edges: 1 % of the larger footprint side, ≥ 1 m."""
        return max(1.0, 0.01 * max(self.width_m, self.height_m))

    @property
    def cross_extension_m(self) -> float:
        """How far (m) the outermost lane lies beyond the ground's side (negative: inside): the point on the
        edge must lie within W/2 of ``n_side`` lanes."""
        return (self.n_side - 1) * self.spacing_m - 0.5 * self.width_m + self.edge_margin_m

    @property
    def along_extension_m(self) -> float:
        """How far (m) before the ground a lane's first photo is taken (and after it its last): the point on
        the edge must lie within H/2 of ``n_front`` photo centres."""
        return (self.n_front - 1) * self.trigger_m - 0.5 * self.height_m + self.edge_margin_m

    @property
    def reach_m(self) -> float:
        """How far (m) beyond the ground the flight reaches: the larger of the lane extension plus the trigger's
        last half distance, the run-out and a turn, and the outermost lane's offset."""
        return max(max(0.0, self.along_extension_m) + self.trigger_m + self.turnaround_m + self.turn_radius_m,
                   max(0.0, self.cross_extension_m))


def survey_geometry(problem: Problem, vehicle: Vehicle) -> SurveyGeometry:
    """The survey geometry of a camera vehicle from the scenario's overlaps and turnaround setting."""
    cam = vehicle.footprint
    if not isinstance(cam, CameraFootprint):
        raise ValueError(f"vehicle {vehicle.name!r} has no camera footprint (mapping needs one)")
    side, front = problem.mission.side_overlap, problem.mission.front_overlap
    turn = problem.planner.mapping.turnaround_m
    if turn is None:
        turn = QGC_TURNAROUND_MULTIROTOR_M if vehicle.kind == VehicleKind.MULTIROTOR else QGC_TURNAROUND_M
    return SurveyGeometry(
        vehicle=vehicle.name, width_m=cam.ground_width_m, height_m=cam.ground_height_m,
        side_overlap=side, front_overlap=front,
        spacing_m=cam.lane_spacing_m(side) * (1.0 - SPACING_MARGIN),
        trigger_m=cam.trigger_distance_m(front) * (1.0 - TRIGGER_MARGIN),
        turnaround_m=float(turn), turn_radius_m=vehicle.turn_radius_m, speed_m_s=vehicle.speed_m_s,
        gsd_cm_px=cam.gsd_cm_px)
