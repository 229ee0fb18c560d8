"""``dresscapture sessions``: list, show, annotate, discard, restore, export, recover sessions."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add this module's command (not implemented yet: adds nothing)."""
