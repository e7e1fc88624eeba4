"""A screenshot of a replay as headless Chromium shows it (the README's picture of the demo):

    .venv/bin/python -m apps.replay_screenshot out/demo.html docs/images/demo_replay.png [--seconds S]

Exit code 1 when the page logged JavaScript errors (they are printed), 0 otherwise.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m apps.replay_screenshot",
                                     description="a screenshot of a replay (headless Chromium)")
    parser.add_argument("html", type=Path)
    parser.add_argument("png", type=Path)
    parser.add_argument("--seconds", type=float, default=10.0, help="how long the replay plays first")
    args = parser.parse_args(argv)
    from systems.replay import screenshot_replay

    console = screenshot_replay(args.html, args.png, seconds=args.seconds)
    errors = [line for line in console if "Uncaught" in line or "Error" in line]
    print(f"wrote {args.png}" + (f"; JavaScript errors: {errors}" if errors else ""))
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
