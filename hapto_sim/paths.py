"""Where the project's data lives: models/ and tasks/ beside the package (editable install), or
a directory named by ``HAPTO_SIM_ROOT``."""

from __future__ import annotations

import os
from pathlib import Path


def _root() -> Path:
    env = os.environ.get("HAPTO_SIM_ROOT")
    if env:
        return Path(env).resolve()
    return Path(__file__).resolve().parent.parent


ROOT: Path = _root()
MODELS_DIR: Path = ROOT / "models"
TASKS_DIR: Path = ROOT / "tasks"
