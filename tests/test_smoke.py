from mavferry.dtn.metrics import analytic_ad
from mavferry.route import Route
from mavferry.scenario import load_scenario


def test_network1_reference_ads():
    sc = load_scenario("missions/network1.toml")
    assert abs(analytic_ad(sc, Route.parse("A,B,C,D,C,B")) - 96.2) < 0.05
    assert abs(analytic_ad(sc, Route.parse("A,B,C,D")) - 128.7) < 0.05
