"""Operator web UI: ``r1-wbc ui`` (placeholder until issue 7 lands)."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``r1-wbc ui`` options to ``parser`` (imports nothing heavy)."""


def run(args: argparse.Namespace) -> int:
    raise NotImplementedError("r1-wbc ui is being built (issue 7)")
