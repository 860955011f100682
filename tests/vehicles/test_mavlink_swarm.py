"""MavlinkSwarm: the keep-out around a lost vehicle, and the system in a diagram flying simulated
vehicles on a reference -- paced by their clock, state from telemetry, a vehicle whose telemetry
stops reported and kept out of."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from drake_vrb.mavlink.link import parse_udp_endpoints
from drake_vrb.quadrotor.controller import FlatTrajectorySource
from drake_vrb.vehicles.ground_link import SwarmLink
from drake_vrb.vehicles.mavlink_swarm import MavlinkSwarm, VehicleLost, keep_out
from drake_vrb.vehicles.session import Session
from drake_vrb.vehicles.simulated import PortLayout


def test_keep_out_goes_round_on_the_vehicles_side_continuously():
    centre, radius, speed = np.zeros((1, 2)), 1.0, 0.1  # leads by 0.05 m of arc
    # A vehicle south of the cylinder whose reference runs north through its centre.
    vehicle = np.array([[0.0, -1.5]])
    targets = []
    for y in np.linspace(-1.2, 3.0, 60):
        p, v, a, adjusted = keep_out([[0.0, y, 2.0]], [[0.0, 1.0, 0.1]], [[0.0, 0.5, 0.0]], vehicle, centre,
                                     radius, speed)
        if adjusted[0]:
            assert np.hypot(*p[0, :2]) == pytest.approx(radius) and v[0, 2] == 0.1
            assert np.linalg.norm(v[0, :2]) <= speed + 1e-12 and abs(v[0, :2] @ p[0, :2]) < 1e-12  # along it
            assert np.linalg.norm(p[0, :2] - vehicle[0]) <= np.linalg.norm(vehicle[0]) - radius + 0.05 + 1e-9
        targets.append(p[0])
        vehicle = p[:, :2]  # a vehicle that reaches each target before the next
    targets = np.array(targets)
    assert np.all(np.hypot(targets[:, 0], targets[:, 1]) >= radius - 1e-9)  # never inside
    # From one target to the next the way never crosses the cylinder (where the reference did).
    for start, end in zip(targets[:-1, :2], targets[1:, :2]):
        u = np.clip(-start @ (end - start) / max((end - start) @ (end - start), 1e-12), 0, 1)
        assert np.linalg.norm(start + u * (end - start)) >= radius - 1e-3  # chords of 5 cm arcs
    np.testing.assert_allclose(targets[-1], [0.0, 3.0, 2.0])  # back on the reference beyond it
    # Clear of the cylinder, with a clear way: unchanged.
    p, v, a, adjusted = keep_out([[3.0, 0.0, 2.0]], [[1.0, 0, 0]], [[0, 0, 0]], [[3.0, -2.0]], centre, radius, speed)
    assert not adjusted[0] and np.all(p == [[3.0, 0.0, 2.0]]) and v[0, 0] == 1.0


SLOTS = np.array([[2.0, 0.0, 2.0], [2.0, 3.0, 2.0]])


def line_reference(t):
    """Vehicle 0 flies from its slot in +y through vehicle 1's slot at 0.5 m/s after 1 s."""
    jets = np.zeros((2, 5, 4))
    jets[:, 0, :3] = SLOTS
    s = max(t - 1.0, 0.0)
    jets[0, 0, 1] += 0.5 * s
    jets[0, 1, 1] = 0.5 if t > 1.0 else 0.0
    return jets


@pytest.mark.slow
def test_mavlink_swarm_flies_paces_and_keeps_out_of_a_lost_vehicle(simulated_vehicles, vehicle_base_port):
    base = vehicle_base_port
    thread = simulated_vehicles(2, layout=PortLayout(base, 0), speedup=2.0)
    link = SwarmLink(parse_udp_endpoints(f"udpin:127.0.0.1:{base}-{base + 1}"))
    try:
        session = Session(link, 2, SLOTS, 0.0, np.zeros((0, 3)), 0.6, 0.225)
        for step in ("discover", "preflight", "assign", "arm", "takeoff", "offboard", "to_slots"):
            session.run_step(step, getattr(session, step))
        builder = DiagramBuilder()
        source = builder.AddSystem(FlatTrajectorySource(2, line_reference))
        swarm = builder.AddSystem(MavlinkSwarm(link, session.system_ids, period=1.0 / 50.0, loss_timeout=0.5))
        builder.Connect(source.get_flat_reference_output_port(), swarm.get_flat_reference_input_port())
        state_log = LogVectorOutput(swarm.get_state_output_port(), builder, 1.0 / 32.0)
        status_log = LogVectorOutput(swarm.get_vehicle_status_output_port(), builder, 1.0 / 32.0)
        simulator = Simulator(builder.Build())
        simulator.AdvanceTo(1.5)
        # Paced by the vehicles' clock: 1.5 s of it went by, give or take a telemetry period.
        lags = np.array(swarm.lags)
        assert abs(np.median(lags)) < 0.1
        # The second vehicle's telemetry stops (its links go silent; it keeps hovering).
        lost = session.system_ids[1]
        for vehicle_link in thread.vehicles.links[lost - 1]:
            vehicle_link.send = lambda *args, **kwargs: 0
        simulator.AdvanceTo(16.0)
        context = swarm.GetMyContextFromRoot(simulator.get_context())
        diagnostics = swarm.diagnostics(context)
        (record,) = diagnostics["lost_vehicles"]
        assert record["system_id"] == lost and record["telemetry_lost"] and "no telemetry" in record["reason"]
        assert diagnostics["adjusted_targets"] > 0
        status = status_log.FindLog(simulator.get_context()).data()
        assert status[1, -1] == 0 and status[0, -1] == 1
        # The first vehicle tracked its reference, went round the hovering one (its true position)
        # at more than the safety distance, and rejoined its reference beyond it.
        truth = thread.vehicles.plant.swarm_state(thread.vehicles.plant.GetMyContextFromRoot(thread.vehicles.context))
        flown = state_log.FindLog(simulator.get_context()).data().T.reshape(-1, 2, 12)
        gap = np.linalg.norm(flown[:, 0, :3] - truth[lost - 1, :3], axis=1)
        assert gap.min() > 0.6 and np.abs(flown[:, 0, 0] - 2.0).max() > 0.5  # round, not through
        np.testing.assert_allclose(flown[112, 0, :3], line_reference(3.5)[0, 0, :3], atol=0.1)
        np.testing.assert_allclose(flown[-1, 0, :3], line_reference(16.0)[0, 0, :3], atol=0.3)
        with pytest.raises(ValueError, match="on_loss"):
            MavlinkSwarm(link, [1], 0.02, on_loss="panic")
        assert issubclass(VehicleLost, RuntimeError)
        for _, system_id, last, _, telemetry_lost in swarm.lost_log:
            assert telemetry_lost
            session.mark_lost(system_id, last)
        session.run_step("return", session.return_home)
        session.run_step("land", session.land)
    finally:
        link.close()
