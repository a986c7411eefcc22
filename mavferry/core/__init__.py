"""Layer 1: errors, files in and out, geodesy, the vehicle profile, the scenario and routes."""
