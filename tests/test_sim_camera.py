"""The mock's camera: DO_SET_CAM_TRIGG_DIST in a mission (and as a command) makes it shoot by distance and send
CAMERA_FEEDBACK per photo; the replay MCAP logs them where tic3_mav.log.photos reads them back."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import pytest

from sim.testing import sample_mission
from tic3_mav.fly.replay import run_replay
from tic3_mav.geo import geodesic_distance_m
from tic3_mav.log.photos import read_camera_feedback
from tic3_mav.mission import MAV_CMD_DO_SET_CAM_TRIGG_DIST, MAV_FRAME_MISSION, MissionItem, camera_plan_figures
from tic3_mav.scenario import load_scenario

pytestmark = pytest.mark.sim


def _with_camera(distance_m: float):
    """The sample multirotor mission with the camera on (every distance_m, one photo at once) after its take-off
    and off after the last leg."""
    m = sample_mission(kind="multirotor", speed_m_s=10.0, legs=2, leg_m=200.0)
    items = list(m.items)
    on = MissionItem(0, MAV_FRAME_MISSION, MAV_CMD_DO_SET_CAM_TRIGG_DIST, 0, 1, distance_m, 0.0, 1.0, 0.0, 0, 0, 0.0)
    off = replace(on, param1=0.0, param3=0.0)
    k_on = next(i for i, it in enumerate(items) if it.command == 22) + 1  # after NAV_TAKEOFF
    k_off = max(i for i, it in enumerate(items) if it.command == 16) + 1  # after the last waypoint
    items = [*items[:k_on], on, *items[k_on:k_off], off, *items[k_off:]]
    items = [replace(it, seq=i) for i, it in enumerate(items)]
    return replace(m, items=tuple(items))


def test_distance_triggering_sends_camera_feedback_per_photo_and_the_mcap_logs_them(tmp_path) -> None:
    """ArduPilot: DO_SET_CAM_TRIGG_DIST param1 metres, param3 = 1 one photo at once (AP_Mission_Commands.cpp);
    AP_Camera_Backend::update takes a photo once the vehicle is trigg_dist (straight line) from the last one;
    each photo is reported by CAMERA_FEEDBACK (send_camera_feedback: img_idx from 1 per boot, lat/lng 1e-7 deg,
    alt MSL and relative m, yaw deg, flags CAMERA_FEEDBACK_PHOTO, completed_captures 0 without a feedback pin:
    as measured on ArduCopter 4.5.6 SITL)."""
    m = _with_camera(20.0)
    expected, first = camera_plan_figures(m)
    assert first == 20.0 and expected > 10
    path = tmp_path / "replay.mcap"
    scen_path = tmp_path / "s.toml"
    scen_path.write_text(_scenario_for(m), encoding="utf-8")
    r = run_replay(load_scenario(scen_path), None, [m], sim_time_limit_s=2000.0, wall_time_limit_s=60.0,
                   mcap_path=path)
    assert r.all_complete
    fb = read_camera_feedback(path)["uav1"]
    assert [f["img_idx"] for f in fb] == list(range(1, len(fb) + 1))  # from 1 per boot, as SITL 4.5.6 counts
    assert abs(len(fb) - expected) <= 2, (len(fb), expected)
    assert all(f["flags"] == 0 and f["completed_captures"] == 0 for f in fb)  # no feedback pin
    assert all(f["alt_rel"] == pytest.approx(100.0, abs=1.0) for f in fb[1:])
    # consecutive photos along a leg are 20 m apart
    gaps = [geodesic_distance_m(a["lat"] * 1e-7, a["lng"] * 1e-7, b["lat"] * 1e-7, b["lng"] * 1e-7)
            for a, b in itertools.pairwise(fb)]
    assert sorted(gaps)[len(gaps) // 2] == pytest.approx(20.0, abs=1.5)
    assert math.isfinite(fb[0]["yaw"])


def _scenario_for(m) -> str:
    """A one-multirotor scenario around the sample mission's home (so the replay can log to MCAP)."""
    return f"""
name = "cam"
[frame]
origin_lat_deg = {m.home_lat_deg}
origin_lon_deg = {m.home_lon_deg}
origin_alt_amsl_m = {m.home_alt_amsl_m}
length_unit = "m"
[area]
polygon = [[-100, -100], [600, -100], [600, 700], [-100, 700]]
[fleet]
d_safe_m = 10
[[vehicles]]
name = "uav1"
type = "multirotor"
speed_m_s = 10
turn_radius_m = 5
altitude_m = 100
entry = {{ xy = [0, 0], heading_deg = 0, t_s = 0 }}
exit = {{ xy = [150, 0], t_min = 30, distance_tolerance_m = 2000, time_tolerance_s = 2000 }}
[vehicles.footprint]
type = "camera"
sensor_width_mm = 13.2
sensor_height_mm = 8.8
focal_length_mm = 6.6
image_width_px = 5472
image_height_px = 3648
"""
