"""``dresscapture evaluate``: the paper's Table I experiment on the MuJoCo twin."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add this module's command (not implemented yet: adds nothing)."""
