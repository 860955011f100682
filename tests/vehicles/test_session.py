"""The checked session: failures name the step and the vehicle; the flight volume is checked
before takeoff and along every transit; a whole session (ArduPilot's GUIDED path) flies out to
the slots and back and lands."""

import numpy as np
import pytest

from drake_vrb.geometry.flight_volume import FenceZone, FlightVolume
from drake_vrb.mavlink.link import parse_udp_endpoints
from drake_vrb.vehicles.ground_link import SwarmLink
from drake_vrb.vehicles.session import Session, SessionError, SessionSettings
from drake_vrb.vehicles.simulated import PortLayout

SLOTS = np.array([[3.0, -1.0, 2.0], [3.0, 1.0, 2.0]])


@pytest.fixture
def two_vehicles(simulated_vehicles, vehicle_base_port):
    def start(autopilot="px4", speedup=1.0):
        simulated_vehicles(2, autopilot, layout=PortLayout(vehicle_base_port, 0), speedup=speedup)
        return SwarmLink(parse_udp_endpoints(f"udpin:127.0.0.1:{vehicle_base_port}-{vehicle_base_port + 1}"))

    return start


def test_too_few_vehicles_fail_discovery(two_vehicles):
    link = two_vehicles()
    try:
        session = Session(link, 3, np.vstack([SLOTS, [3.0, 3.0, 2.0]]), 0.0, np.zeros((0, 3)), 0.6, 0.225,
                          SessionSettings(discover_timeout=2.0))
        with pytest.raises(SessionError, match=r"discover: heard 2 of 3 vehicles within 2 s \(system ids \[1, 2\]\)"):
            session.run_step("discover", session.discover)
        assert session.steps[-1]["ok"] is False
    finally:
        link.close()


def test_preflight_names_the_vehicle_in_an_obstacle_or_out_of_the_area(two_vehicles):
    link = two_vehicles()
    try:
        # Vehicle 2 stands at (0, 2): a cylinder there.
        session = Session(link, 2, SLOTS, 0.0, np.array([[0.2, 2.0, 0.3]]), 0.6, 0.225)
        session.discover()
        with pytest.raises(SessionError, match=r"preflight: vehicle 2: stands inside obstacle 0 \(its centre needs "
                                               r"0.53 m\)"):
            session.preflight()
        far = Session(link, 2, SLOTS + [100.0, 0.0, 0.0], 0.0, np.zeros((0, 3)), 0.6, 0.225)
        far.discover()
        with pytest.raises(SessionError, match=r"preflight: vehicle 1: stands at .* outside the scenario's area"):
            far.preflight()
    finally:
        link.close()


@pytest.mark.slow
def test_an_ardupilot_session_flies_out_and_back(two_vehicles):
    link = two_vehicles("ardupilot", speedup=2.0)
    try:
        session = Session(link, 2, SLOTS, 0.0, np.array([[1.5, 0.0, 0.3]]), 0.6, 0.225)
        for step in ("discover", "preflight", "assign", "arm", "takeoff", "offboard", "to_slots"):
            session.run_step(step, getattr(session, step))
        assert session.system_ids == [1, 2]  # vehicle 1 at (0, 0) -> slot (3, -1)
        assert [link.vehicles[i].mode for i in (1, 2)] == ["GUIDED", "GUIDED"]
        for i, slot in zip(session.system_ids, SLOTS):
            np.testing.assert_allclose(link.world_state(i)[:3], slot, atol=0.3)
        assert session.failsafe_parameters[1] == {"GUID_TIMEOUT": pytest.approx(3.0)}
        session.run_step("return", session.return_home)
        session.run_step("land", session.land)
        assert all(r.landed_state == 1 and not r.armed for r in link.vehicles.values())
        for i in (1, 2):
            np.testing.assert_allclose(link.world_state(i)[:2], session.spawn[i][:2], atol=0.3)
        assert [step["step"] for step in session.steps if step["ok"]][-2:] == ["return", "land"]
    finally:
        link.close()


def test_preflight_refuses_a_vehicle_outside_the_flight_volume(two_vehicles):
    """The vehicles stand at (0, 0) and (0, 2); the check names the vehicle, the key and the
    boundary -- the fence (standing) and the ceiling (its takeoff column)."""
    link = two_vehicles()
    try:
        fenced = FlightVolume(inclusion=FenceZone(polygon=[[-5.0, -5.0], [5.0, -5.0], [5.0, 1.5], [-5.0, 1.5]]))
        session = Session(link, 2, SLOTS, 0.0, np.zeros((0, 3)), 0.6, 0.225, volume=fenced)
        session.discover()
        with pytest.raises(SessionError, match=r"preflight: vehicle 2: stands outside the flight volume: "
                                               r"flight_volume.inclusion: at \(-?0.00\d, 2.00\d, -?0.00\d\) is "
                                               r"inside the fence edge"):
            session.preflight()
        low = Session(link, 2, SLOTS, 0.0, np.zeros((0, 3)), 0.6, 0.225, volume=FlightVolume(ceiling=2.8))
        low.discover()
        with pytest.raises(SessionError, match=r"preflight: vehicle 1: would take off out of the flight volume: "
                                               r"flight_volume.ceiling: at \(-?0.00\d, -?0.00\d, 2.5\d\d\) is "
                                               r"0.[23]\d\d m from the ceiling, within the margin 0.525 m"):
            low.preflight()
    finally:
        link.close()


def test_transits_are_checked_against_the_flight_volume():
    """A transit layer that does not fit under the ceiling, or a path across an exclusion zone, is
    refused naming the vehicle (planning needs no link)."""
    start, goal = np.array([[0.0, 0.0, 2.5]]), np.array([[6.0, 0.0, 2.0]])
    for volume, boundary in ((FlightVolume(ceiling=2.9), "ceiling"),
                             (FlightVolume(exclusions=[FenceZone(center=[3.0, 0.0], radius=1.0)]), "exclusions")):
        session = Session(None, 1, goal, 0.0, np.zeros((0, 3)), 0.6, 0.225, volume=volume)
        with pytest.raises(SessionError, match=rf"to_slots: vehicle 7: the transit would leave the flight volume: "
                                               rf"flight_volume.{boundary}"):
            session.plan("to_slots", [7], start, goal)
    roomy = Session(None, 1, goal, 0.0, np.zeros((0, 3)), 0.6, 0.225, volume=FlightVolume(ceiling=4.0))
    assert roomy.plan("to_slots", [7], start, goal).duration > 0
