"""``dresscapture robot``: the real FR3 pair — check, calibrate, recover from errors."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add this module's command (not implemented yet: adds nothing)."""
