"""Operator input: the port contract of every source, the stick filter (Sec. IV), the scripted
operator of a scenario file and the live devices (Meshcat gamepad and keyboard, USB joystick,
MAVLink), one module each."""
