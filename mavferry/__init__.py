"""mavferry: mission planner for UAV message ferries.

Importing the package registers the Gymnasium environment ``mavferry/Ferry-v0``.
"""

from __future__ import annotations

import gymnasium

__version__ = "0.1.0"

if "mavferry/Ferry-v0" not in gymnasium.registry:
    gymnasium.register(id="mavferry/Ferry-v0", entry_point="mavferry.dtn.env:FerryEnv")
