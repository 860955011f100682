# Base scenario of the safety battery's 50-quad sessions (safety_battery.yaml): a grid, a circle
# and the letter X at 1.2 m spacing (formations/fifty_quads.yaml), default fields and VRB
# dynamics. The random sessions replace the operator, the obstacles and the duration.
num_quads: 50
formations: ../../formations/fifty_quads.yaml
initial_formation: Grid
initial_vrb: {position: [0.0, 0.0, 2.0], yaw: 0.0}
duration: 30.0
visualization: {edges: false, period: 0.0625}
