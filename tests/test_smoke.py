from mavferry.core.route import Route
from mavferry.dtn.metrics import analytic_ad


def test_network1_reference_ads(network1):
    assert abs(analytic_ad(network1, Route.parse("A,B,C,D,C,B")) - 96.2) < 0.05
    assert abs(analytic_ad(network1, Route.parse("A,B,C,D")) - 128.7) < 0.05
