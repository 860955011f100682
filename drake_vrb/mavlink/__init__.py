"""MAVLink protocol pieces shared by every link the program opens: frame conventions (ENU/FLU
here, NED/FRD on the wire), endpoints and message signing."""
