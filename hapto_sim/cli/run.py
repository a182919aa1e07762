"""``hapto-sim run``: placeholder registered until the models issue lands."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:  # pragma: no cover - replaced
    pass
