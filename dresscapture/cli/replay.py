"""``dresscapture replay``: preview and execute a generated path on a backend, with safety."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add this module's command (not implemented yet: adds nothing)."""
