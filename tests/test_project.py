"""Project set-up: the README's two commands, CI running the same test command, CLI help."""

from __future__ import annotations

import subprocess
import sys

from hapto_sim.cli import COMMAND_MODULES
from hapto_sim.paths import ROOT


def _readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text().splitlines()
    start = text.index("```bash")
    return [line for line in text[start + 1 : start + 3]]


def test_readme_opens_with_two_commands() -> None:
    lines = (ROOT / "README.md").read_text().splitlines()
    assert lines[0].startswith("# ")
    main_job, tests = _readme_commands()
    assert main_job.startswith("python3 -m venv .venv && ") and "hapto-sim" in main_job
    assert tests.startswith("python3 -m venv .venv && ") and "pytest" in tests


def test_ci_runs_the_readme_test_command_verbatim() -> None:
    _, tests = _readme_commands()
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert tests in ci


def test_every_subcommand_has_help() -> None:
    for name in COMMAND_MODULES:
        proc = subprocess.run(
            [sys.executable, "-m", "hapto_sim.cli", name, "--help"],
            capture_output=True,
            text=True,
        )
        assert proc.returncode == 0, (name, proc.stderr)
        assert "usage: hapto-sim " + name in proc.stdout
        assert len(proc.stdout.splitlines()) > 5
