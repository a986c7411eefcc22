"""Layer 6: MAVLink protocol state machines, the pymavlink driver, telemetry, the local stub launcher."""
