# Base scenario of the safety battery's 200-quad sessions (safety_battery.yaml): the letters
# M, S, L of the paper's Fig. 7 (formations/msl_200.yaml) with the DEFAULT fields (not the
# tuned ones of paper_200_msl.yaml), at 64 Hz like that scenario. The random sessions replace
# the operator, the obstacles and the duration.
num_quads: 200
formations: ../../formations/msl_200.yaml
initial_formation: M
initial_vrb: {position: [0.0, 0.0, 3.0], yaw: 0.0}
duration: 30.0
rates: {controller: 0.015625, planning: 0.015625}
visualization: {edges: false, period: 0.0625}
