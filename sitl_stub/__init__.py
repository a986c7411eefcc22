"""sitl_stub: a software-in-the-loop stub autopilot speaking MAVLink (ArduCopter-like)."""
