"""The ground side against simulated vehicles: vehicles told apart by system id on a shared port
(PX4's instances above 9), commands acknowledged, world frame from HOME_POSITION, clock rate,
statistics, keepalive."""

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drake_vrb.mavlink.link import parse_udp_endpoints
from drake_vrb.vehicles.flight_log import link_statistics, log_arrays
from drake_vrb.vehicles.ground_link import SwarmLink
from drake_vrb.vehicles.simulated import PortLayout


def test_twelve_vehicles_three_on_one_port_are_told_apart_by_system_id(simulated_vehicles, vehicle_base_port):
    base = vehicle_base_port
    vehicles = simulated_vehicles(12, layout=PortLayout(base, 0), speedup=1.0).vehicles
    link = SwarmLink(parse_udp_endpoints(f"udpin:127.0.0.1:{base}-{base + 9}"))
    try:
        assert link.wait_until(lambda: len(link.vehicles) == 12 and all(
            r.home is not None and r.quaternion is not None for r in link.vehicles.values()), 10.0)
        assert sorted(link.vehicles) == list(range(1, 13))
        # Every socket on both sides is bound to loopback by default.
        bound = [udp.local_address for udp in link.links] + [udp.local_address for links in vehicles.links
                                                              for udp in links]
        assert {host for host, _ in bound} == {"127.0.0.1"} and len(bound) == 10 + 12
        shared = {link.vehicles[i].link.local_address[1] for i in (10, 11, 12)}
        assert shared == {base + 9}  # PX4: instances above 9 all send to base + 9
        link.world_reference = vehicles.home
        for i in range(1, 13):
            state = link.world_state(i)
            np.testing.assert_allclose(state[:3], vehicles.spawn[i - 1], atol=0.02)  # from HOME_POSITION
            np.testing.assert_allclose(state[5], 0.5 * np.pi, atol=1e-6)  # facing north
        # A command to vehicle 11 reaches vehicle 11 only, through the shared socket.
        result, _ = link.command(11, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [1.0])
        assert result == mavlink.MAV_RESULT_ACCEPTED
        assert link.wait_until(lambda: link.vehicles[11].armed, 3.0)
        assert [i for i, r in link.vehicles.items() if r.armed] == [11]
        link.wait_until(lambda: False, 1.5)  # a couple of TIMESYNC round trips
        stats = link_statistics(link)
        assert all(s["messages_lost"] == 0 and s["messages_per_second"] > 20 for s in stats.values())
        assert stats["11"]["round_trip_median_s"] < 0.5
    finally:
        link.close()


def test_clock_rate_and_keepalive(simulated_vehicles, vehicle_base_port):
    base = vehicle_base_port
    simulated_vehicles(1, layout=PortLayout(base, 0), speedup=2.0)
    link = SwarmLink(parse_udp_endpoints(f"udpin:127.0.0.1:{base}"), rate=50.0)
    try:
        assert link.wait_until(lambda: 1 in link.vehicles and link.vehicles[1].home is not None, 10.0)
        link.world_reference = link.vehicles[1].home[:3]
        link.wait_until(lambda: False, 1.5)
        assert 1.2 < link.clock_rate(1) < 2.2  # 2x asked; a loaded machine may not keep it
        # One target, then the keepalive repeats it as a hold (velocity zero) while we are busy.
        link.start_keepalive()
        link.send_target(1, [0.0, 0.0, 2.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.0)
        start = link.keepalive_targets
        link.wait_until(lambda: False, 0.5)
        link.stop_keepalive()
        assert link.keepalive_targets - start >= 5
        log = log_arrays(link)
        assert np.all(log["sent_velocity"][1:] == 0) and log["sent_velocity"][0, 0] == 1.0
        assert np.all(log["sent_position"] == [0.0, 0.0, 2.0])
    finally:
        link.close()
