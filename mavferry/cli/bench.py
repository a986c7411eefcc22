"""``mavferry bench ...``: benchmarks that print what they measure."""

from __future__ import annotations

from mavferry.cli.common import bench_app

__all__ = ["bench_app"]
