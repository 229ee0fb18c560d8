"""``dresscapture record``: record trials from a backend into the session store."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add this module's command (not implemented yet: adds nothing)."""
