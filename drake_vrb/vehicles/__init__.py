"""MAVLink vehicles: simulated PX4 / ArduPilot quadrotors that real ground stations can fly, and
the system that flies the swarm on real or simulated vehicles."""
