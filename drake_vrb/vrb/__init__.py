"""The Virtual Rigid Body: its kinematics (Prop. 1/2), its teleoperated and keyframed
trajectory sources and its own obstacle field V1."""
