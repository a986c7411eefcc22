"""MAVProxy (a real third-party ground station) loads the fence file ``compile --fence``
writes and uploads it to sitl-stub with mission_type FENCE (issue 24)."""

from __future__ import annotations

import pytest
from test_interop import Session, _mavproxy

from mavferry.core.scenario import load_scenario
from mavferry.link.driver import VehicleLink
from mavferry.mission.fence import fence_diffs, scenario_fence
from mavferry.mission.formats import write_fence

pytestmark = [pytest.mark.interop, pytest.mark.sitl]


def test_mavproxy_fence_load_uploads_our_fence(start_stub, tmp_path, missions_dir):
    mavproxy = _mavproxy()
    if mavproxy is None:
        pytest.skip("MAVProxy is not installed (pip install --no-deps MAVProxy pyserial)")
    sc = load_scenario(missions_dir / "airspace1.toml")
    fence = scenario_fence(sc)
    write_fence(fence, tmp_path / "fence.txt")
    stub = start_stub(speedup=1, home=(sc.home_lat_deg, sc.home_lon_deg, 100.0))
    session = Session(
        [*mavproxy, f"--master={stub.url}", "--default-modules=fence,param,cmdlong",
         "--state-basedir", str(tmp_path)],
        tmp_path,
    )  # fmt: skip
    try:
        session.expect("online system 1")
        session.send("fence load fence.txt")
        session.expect(f"Loaded {len(fence)} fence items from fence.txt")
        session.expect("ACCEPTED")
        session.send("exit")
    finally:
        session.close()
    # what MAVProxy uploaded (float MISSION_ITEMs) is our fence, to the degE7
    with VehicleLink.connect(stub.url, timeout=5) as link:
        held = link.download_fence()
    assert fence_diffs(fence, held) == []
