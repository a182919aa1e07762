"""Where the project's data lives: models/ and tasks/ beside the package (editable install), or
a directory named by ``HAPTO_SIM_ROOT``; session logs in a per-user data directory."""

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
FREE_PRACTICE_TASK: Path = TASKS_DIR / "practice" / "free_practice.toml"


def default_log_dir() -> Path:
    """Where ``serve`` writes session logs unless ``--log-dir`` says otherwise: the per-user data
    directory (platformdirs: ``$XDG_DATA_HOME/hapto_sim/sessions``, by default
    ``~/.local/share/hapto_sim/sessions`` on Linux)."""
    import platformdirs

    return Path(platformdirs.user_data_dir("hapto_sim", appauthor=False)) / "sessions"
