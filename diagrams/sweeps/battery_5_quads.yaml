# Base scenario of the safety battery's five-quad sessions (safety_battery.yaml): the paper's
# five-quad formations at 1.5 m, default fields and VRB dynamics (top speed 1 m/s). The random
# sessions replace the operator, the obstacles and the duration.
num_quads: 5
formations: ../../formations/five_quads.yaml
initial_formation: Trapezoid
initial_vrb: {position: [0.0, 0.0, 1.5], yaw: 0.0}
duration: 30.0
