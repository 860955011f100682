"""MavlinkVehicles' link handling: a ground station installs a signing key with SETUP_SIGNING;
once a key is set only a signed request may change it."""

import select
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drake_vrb.mavlink.link import open_udp_link, signing_timestamp
from drake_vrb.mavlink.link_signing import LinkSigning
from drake_vrb.vehicles.simulated import PortLayout

KEY, OTHER = bytes(range(32)), bytes(range(1, 33))


def heard(link, timeout=1.0):
    end, out = time.monotonic() + timeout, []
    while time.monotonic() < end:
        select.select([link.sock], [], [], 0.05)
        out += [m for m, _ in link.receive()]
    return out


def test_setup_signing_installs_a_key_that_only_a_signed_request_replaces(simulated_vehicles, vehicle_base_port):
    thread = simulated_vehicles(1, layout=PortLayout(vehicle_base_port, 0),
                                signing_factory=lambda key: LinkSigning(key))
    vehicle = thread.vehicles
    port = PortLayout(vehicle_base_port, 0).api_local(0)
    ground = open_udp_link(remote=("127.0.0.1", port), system_id=255, component_id=190)
    try:
        assert not any(m.get_signed() for m in heard(ground, 0.3))
        ground.send(mavlink.MAVLink_setup_signing_message(1, 1, KEY, signing_timestamp()))
        heard(ground, 0.3)
        assert vehicle.links[0][0].mav.signing.secret_key == KEY
        LinkSigning(KEY).setup(ground)  # the ground station now signs with the new key
        assert all(m.get_signed() for m in heard(ground, 0.5)[-5:])  # telemetry signed
        # An unsigned request cannot take over the vehicle: refused by the link, counted.
        rogue = open_udp_link(remote=("127.0.0.1", port), system_id=254, component_id=190)
        try:
            rogue.send(mavlink.MAVLink_setup_signing_message(1, 1, OTHER, signing_timestamp()))
            heard(ground, 0.3)
            assert vehicle.links[0][0].mav.signing.secret_key == KEY
            assert vehicle.links[0][0].counters.unsigned_rejected >= 1
        finally:
            rogue.close()
        # The key holder may change it.
        ground.send(mavlink.MAVLink_setup_signing_message(1, 1, OTHER, signing_timestamp()))
        heard(ground, 0.3)
        assert vehicle.links[0][0].mav.signing.secret_key == OTHER
        assert vehicle.vehicles.stats[0]["in SETUP_SIGNING"] == 2
    finally:
        ground.close()
