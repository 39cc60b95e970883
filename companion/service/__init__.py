"""The live service: MAVLink link, injection into the autopilot, Zenoh publishing."""
