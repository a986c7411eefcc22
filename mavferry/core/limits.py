"""The supported input range: what a scenario or a mission may ask of mavferry.

Every bound here is enforced where the input is read (scenario loading, mission
files, ``validate``) with one line naming the file and the field, so that a value
a ferry cannot mean never reaches the arithmetic (a speed of 1e-300 m/s, a
hover of 1e308 s, a rate of 1e300 msg/s would overflow later, far from the
file). ``docs/scenarios.md`` and ``docs/missions.md`` state the same table.
"""

from __future__ import annotations

# ---- scenarios -------------------------------------------------------------------

#: Nodes in a scenario. The cycle search that scales (:mod:`mavferry.timing.adsearch`)
#: takes ~25 s at 50 nodes and ~90 s at 200 on this 2-core machine (docs/learners.md);
#: beyond this a scenario is refused rather than run for hours.
MAX_NODES = 250

#: Ground speed of the ferry (``uav.speed_m_s``, ``vehicle.speed_cap_m_s``), m/s.
MIN_SPEED_M_S = 0.1
MAX_SPEED_M_S = 100.0

#: Cruise altitude above home (``uav.altitude_m``), m.
MAX_ALTITUDE_M = 10_000.0

#: Hover at a node (``uav.hover_s``) and a waypoint hold in a mission, s.
MAX_HOLD_S = 3600.0

#: One flow's message rate (``traffic``), msg/s.
MAX_RATE_MSG_S = 100.0

#: Traffic that changes (``[traffic] model``): the on/off sojourn means ``mean_on_s``
#: (at least :data:`MIN_SOJOURN_S`) and ``mean_off_s`` (0 = Poisson), a schedule's
#: ``day_s`` (at least :data:`MIN_DAY_S`), all at most :data:`MAX_TRAFFIC_S` (30 days),
#: and a period's ``factor`` (and a source's within it) at most :data:`MAX_TRAFFIC_FACTOR`.
#: Beyond them the long-run traffic underflows to 0 or the generator runs for ever.
MIN_SOJOURN_S = 1.0
MIN_DAY_S = 60.0
MAX_TRAFFIC_S = 30 * 86_400.0
MAX_TRAFFIC_FACTOR = 100.0

#: Distance between any two nodes, and from home to any node, m.
MAX_DISTANCE_M = 100_000.0

#: Messages one sampled simulation may generate (a comparison row's simulated AD, each of
#: its two replays; validate's replays). Every exact figure (the analytic AD of a route,
#: the planned and flown AD of a timeline) comes from a closed form that needs no messages
#: (:func:`mavferry.dtn.metrics.timeline_ad`); the simulation is a cross-check, and beyond
#: this budget it simulates a thinned sample of the traffic and says so (``sim_share``,
#: ``sim_messages``) — never a refusal.
SIM_MESSAGE_BUDGET = 2_000_000
#: The fewest laps a fleet row simulates when its asked laps would exceed the budget.
MIN_SIM_LAPS = 10

#: Visits one route simulation may lay out ((laps + 3) × visits per lap), checked before
#: any work (``--sim-laps`` 10⁹ is refused in one line, not run out of memory); the
#: default 400 laps of a 250-node round robin are 100,750.
MAX_SIM_VISITS = 2_000_000

#: Messages the online ferry (``simulate``, ``fly``, ``bench adaptive``) may generate: its
#: controllers decide on every message's state, so it is refused before the flight beyond.
MAX_ONLINE_MESSAGES = 10_000_000

#: Length of a node id and of a scenario name, characters.
MAX_ID_CHARS = 32
MAX_NAME_CHARS = 64
MAX_TEXT_CHARS = 4096

# ---- files -----------------------------------------------------------------------

#: Largest scenario or vehicle file read, bytes (a 50-node full matrix is ~30 KB).
MAX_SCENARIO_BYTES = 1 << 20

#: Largest mission file read, bytes (65,535 items of a pretty-printed .plan fit).
MAX_MISSION_BYTES = 64 << 20

# ---- missions --------------------------------------------------------------------

#: Items in a mission, home included: MISSION_COUNT carries a uint16.
MAX_MISSION_ITEMS = 65_535

#: DO_JUMP repeat count: ArduPilot stores it as an int16 (-1 = forever).
MAX_JUMP_REPEAT = 32_767

#: Cycle-waypoint visits ``validate`` flies (more needs ``--laps``).
MAX_VALIDATE_VISITS = 20_000

#: Planned flight time ``validate`` flies, s of vehicle time (30 days).
MAX_VALIDATE_FLIGHT_S = 30 * 86_400.0
