"""One quadrotor model for the whole swarm: parameters, Drake-exact dynamics, differential
flatness, Lee's SE(3) controller and the hover linearization."""
