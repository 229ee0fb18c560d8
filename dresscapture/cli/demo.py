"""``dresscapture demo-synthetic``: the method on synthetic demonstrations, headless."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``demo-synthetic`` command (not implemented yet: adds nothing)."""
