"""MAVLink vehicles: simulated PX4 / ArduPilot quadrotors that real ground stations can fly, and
the system that flies the swarm on real or simulated vehicles.

Simulated vehicles (``drake-vrb vehicles``): ``airframe`` (the project's quadrotor dynamics on
flat ground), ``onboard_control`` (a PX4-style cascade), ``commander`` (arming, modes, failsafes),
``parameters``, ``telemetry`` and ``autopilots`` (the PX4 and ArduCopter flavours of MAVLink),
``vehicle_links`` (the LeafSystem at the UDP edge) and ``simulated`` (the diagram and its ports).

Ground side (``drake-vrb fly``): ``ground_link`` (links to N vehicles by system id), ``transit``
(collision-free paths to and from the formation), ``session`` (the checked sequence),
``mavlink_swarm`` (the vehicles as the swarm diagram's plant) and ``flight_log``.
"""
