"""``sitl-stub`` / ``python -m sitl_stub``."""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> None:
    """Entry point (the autopilot itself is filled in by the stub-autopilot issue)."""
    print("sitl-stub: not implemented yet", file=sys.stderr)
    sys.exit(1)


if __name__ == "__main__":
    main()
