"""One quadrotor model for the whole swarm: parameters, Drake-exact dynamics (or the true quads'
model: RotorPy's aerodynamics and motors, model error), differential flatness, Lee's SE(3)
controller and the hover linearization."""
