"""The ground side of the vehicles' own fences against simulated PX4 and ArduPilot vehicles: the
session's ``fence`` step uploads the flight volume, reads it back, sets the parameters in each
autopilot's encoding; a refusal names the vehicle and what it said; a vehicle flown out of its
fence takes the action and the breach is reported."""

import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drake_vrb.geometry.flight_volume import FenceZone, FlightVolume
from drake_vrb.mavlink.fence import POLYGON_INCLUSION, FenceItem, fence_items
from drake_vrb.mavlink.link import parse_udp_endpoints
from drake_vrb.vehicles import commander as C
from drake_vrb.vehicles.fence_upload import FenceUploadError, breach_reports, same_items, upload_items
from drake_vrb.vehicles.ground_link import SwarmLink
from drake_vrb.vehicles.session import Session, SessionError
from drake_vrb.vehicles.simulated import PortLayout

SLOTS = np.array([[3.0, -1.0, 2.0], [3.0, 1.0, 2.0]])
VOLUME = FlightVolume(ceiling=6.0, margin=0.2, inclusion=FenceZone(polygon=[[-4, -4], [8, -4], [8, 6], [-4, 6]]),
                      exclusions=[FenceZone(center=[-2.0, 4.0], radius=1.0)])


@pytest.fixture
def fenced_session(simulated_vehicles, vehicle_base_port):
    started = []

    def start(autopilot, action="hold", volume=VOLUME, speedup=2.0):
        thread = simulated_vehicles(2, autopilot, layout=PortLayout(vehicle_base_port, 0), speedup=speedup)
        link = SwarmLink(parse_udp_endpoints(f"udpin:127.0.0.1:{vehicle_base_port}-{vehicle_base_port + 1}"))
        started.append(link)
        session = Session(link, 2, SLOTS, 0.0, np.zeros((0, 3)), 0.6, 0.225, volume=volume, fence_action=action)
        for step in ("discover", "preflight"):
            session.run_step(step, getattr(session, step))
        return thread, link, session

    yield start
    for link in started:
        link.close()


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_the_fence_step_uploads_verifies_and_sets_the_parameters(fenced_session, autopilot):
    thread, link, session = fenced_session(autopilot)
    session.run_step("fence", session.fence)
    report = session.fence_report
    assert report["items"] == 5 and report["zones"] == "inclusion polygon (4 vertices), exclusion circle (r 1 m)"
    expected = {"px4": {"GF_ACTION": 2, "GF_MAX_VER_DIST": 6.0},
                "ardupilot": {"FENCE_ENABLE": 1, "FENCE_ACTION": 4, "FENCE_TYPE": 15, "FENCE_MARGIN": 0.2,
                              "FENCE_ALT_MAX": 6.0, "FENCE_ALT_MIN": 0.0}}[autopilot]
    for i in (1, 2):
        assert report["parameters"][str(i)] == pytest.approx(expected, abs=1e-6)
        assert {name: link.vehicles[i].params[name] for name in expected} == pytest.approx(expected, abs=1e-6)
    # What the vehicles hold (read from their simulation a few of its updates later: an update
    # answers before its new state is written): the items as sent, and limits from the parameters.
    link.wait_until(lambda: False, 0.1)
    vehicles = thread.vehicles.vehicles
    context = vehicles.GetMyContextFromRoot(thread.vehicles.context)
    items = fence_items(VOLUME, session.world_reference)
    assert all(same_items(items, fence.items) for fence in vehicles.fences(context))
    settings = vehicles.autopilot.settings(vehicles.parameter_values(context))
    assert np.all(settings[:, C.S_FENCE_ALT_MAX] == 6.0) and np.all(settings[:, C.S_FENCE_ZONES] == 1)
    assert session.report()["fence"] is report


def test_a_refused_fence_names_the_vehicle_and_its_reason(fenced_session):
    """ArduPilot validates the whole fence at the end: a two-vertex polygon is refused with
    MAV_MISSION_ERROR and its STATUSTEXTs."""
    _, link, session = fenced_session("ardupilot")
    pair = (FenceItem(POLYGON_INCLUSION, 2.0, 473977000, 85456000), FenceItem(POLYGON_INCLUSION, 2.0, 473978000,
                                                                                 85456000))
    with pytest.raises(FenceUploadError, match=r"fence upload refused: MAV_MISSION_ERROR \(it said: 'Invalid "
                                               r"vertex count \(2\)'; 'Fence validation failed'\)") as refused:
        upload_items(link, [1, 2], pair)
    assert refused.value.system_id == 1
    high = Session(link, 2, SLOTS, 0.0, np.zeros((0, 3)), 0.6, 0.225, volume=FlightVolume(ceiling=-1.0, ground=False),
                   fence_action="hold")
    high.system_ids, high.spawn, high.world_reference = session.system_ids, session.spawn, session.world_reference
    with pytest.raises(SessionError, match=r"fence: vehicle 1: flight_volume.ceiling: -1 m is not above the "
                                           r"vehicle's home"):
        high.fence()


@pytest.mark.slow
@pytest.mark.parametrize("autopilot, mode", [("px4", "AUTO.LOITER"), ("ardupilot", "BRAKE")])
def test_a_vehicle_flown_out_of_its_fence_holds_and_the_breach_is_reported(fenced_session, autopilot, mode):
    """Sent to a target past the fence's east edge (x = 8 m), the vehicle takes its fence action
    (hold: PX4 Hold, ArduCopter Brake), leaves offboard control, and breach_reports has what its
    autopilot said (ArduPilot also its FENCE_STATUS: one breach, of the boundary)."""
    thread, link, session = fenced_session(autopilot)
    for step in ("fence", "assign", "arm", "takeoff", "offboard"):
        session.run_step(step, getattr(session, step))
    i = session.system_ids[0]
    height = link.world_state(i)[2]
    end = time.monotonic() + 10.0  # the mode shows in the next heartbeat (1 Hz)
    while link.vehicles[i].mode != mode and time.monotonic() < end:
        link.send_target(i, [14.0, link.world_state(i)[1], height], np.zeros(3), np.zeros(3), 0.0)
        link.poll(timeout=0.02)
    assert link.vehicles[i].mode == mode
    link.forget_target(i)
    link.wait_until(lambda: False, 8.0 / 2.0)  # 8 s of the vehicles' clock: back at the hold and settled
    state = link.world_state(i)
    assert 8.0 < state[0] < 12.0 and np.linalg.norm(state[6:9]) < 0.1  # past the edge, short of the target
    reports = breach_reports(link, session.system_ids, since=session.fence_report["time"])
    assert list(reports) == [str(i)]
    texts = reports[str(i)]["texts"]
    if autopilot == "px4":
        assert texts == ["Geofence: approaching or outside geofence"] and reports[str(i)]["fence_status"] is None
    else:
        assert texts == ["Polygon fence breached"]
        status = reports[str(i)]["fence_status"]
        assert (status["breach_status"], status["breach_count"], status["breach_type"]) == (
            1, 1, mavlink.FENCE_BREACH_BOUNDARY)
    session.run_step("return", session.return_home)  # back inside: the ground station takes over again
    session.run_step("land", session.land)
    assert all(not link.vehicles[k].armed for k in session.system_ids)
    if autopilot == "ardupilot":
        assert "Fence breach cleared" in [text for _, _, text in link.vehicles[i].texts]
