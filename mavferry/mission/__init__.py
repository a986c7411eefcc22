"""Missions: the item model, the compiler, ground-station file formats, the MAVLink link."""
