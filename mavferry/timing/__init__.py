"""Layer 2: how long legs and cycles take under a vehicle profile, and the cycle search on those times."""
