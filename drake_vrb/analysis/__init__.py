"""Linear analysis of the whole swarm loop: linearizations at operating points, modes, frequency
responses, disturbance spreading, string stability and rate and latency limits."""
