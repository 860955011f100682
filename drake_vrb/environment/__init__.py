"""The world the quads fly in: wind, downwash, the estimated state, the seeded noise, and the
``environment`` scenario key with its presets; the aerodynamics and motors of the true quads
are the plant's (``quadrotor.aerodynamics``, ``quadrotor.plant_model``)."""
