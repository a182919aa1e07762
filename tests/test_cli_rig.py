"""``hapto-sim rig``: the CLI contract of the foundation issue."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hapto_sim.cli import main

STATE_KEYS = {"xs", "xs_dot", "PL", "xsp", "xm", "xm_dot"}


def _json(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[dict, str]:
    """Run ``hapto-sim rig ... --json``; returns the JSON object and stderr."""
    assert main(["rig", *argv, "--json"]) == 0
    captured = capsys.readouterr()
    return json.loads(captured.out), captured.err


def test_json_contract(capsys: pytest.CaptureFixture[str]) -> None:
    s, _ = _json(capsys, "--controller", "force", "--duration", "2")
    for key in (
        "controller", "gains", "final_state", "equilibrium", "max_abs_position_error",
        "max_abs_force_error", "lyapunov_max_increase", "conditions", "linear_stability",
        "realtime_factor",
    ):  # fmt: skip
        assert key in s
    assert s["controller"] == "force"
    assert s["gains"] == {"k_p": 9.2e-11, "K_ps": 1.0, "alpha": 2.0, "K_fs": 8e-05}
    assert set(s["final_state"]) == STATE_KEYS and set(s["equilibrium"]) == STATE_KEYS
    assert s["equilibrium"]["xs"] == pytest.approx(0.02)
    assert {"name", "holds", "value", "bound", "detail"} <= set(s["conditions"][0])
    assert s["linear_stability"]["stable"] is True
    assert s["realtime_factor"] > 1.0


def test_displacement_modes_report_no_force_error(capsys: pytest.CaptureFixture[str]) -> None:
    s, _ = _json(capsys, "--controller", "free", "--duration", "1.5")
    assert s["max_abs_force_error"] is None
    assert s["equilibrium"]["xs"] == pytest.approx(0.04)


def test_failing_condition_warns_by_name(capsys: pytest.CaptureFixture[str]) -> None:
    """The thesis' own combined-mode gains violate (5.137); the run goes on with a warning."""
    s, err = _json(capsys, "--controller", "combined", "--duration", "1")
    assert "warning: stability condition (5.137) fails" in err
    failing = {c["name"] for c in s["conditions"] if not c["holds"]}
    assert failing == {"(5.137)"}
    cond = next(c for c in s["conditions"] if c["name"] == "(5.137)")
    assert cond["value"] == 60.0 and cond["bound"] == pytest.approx(0.7649, rel=1e-3)


def test_failing_condition_warning_goes_to_stderr(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["rig", "--controller", "free", "--duration", "1", "--json"]) == 0
    err = capsys.readouterr().err
    assert "warning: stability condition (5.96) fails" in err


def test_unstable_gains_are_refused_unless_allowed(capsys: pytest.CaptureFixture[str]) -> None:
    args = ["rig", "--controller", "free", "--gain", "K_p4=1e-5", "--duration", "0.5"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "locally unstable" in err and "--allow-unstable" in err
    assert main([*args, "--allow-unstable", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["linear_stability"]["stable"] is False
    assert out["linear_stability"]["max_real_eigenvalue"] > 0


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--controller", "force", "--gain", "k_p=abc"], "k_p"),
        (["--controller", "force", "--gain", "bogus=1"], "bogus"),
        (["--controller", "force", "--gain", "k_p=nan"], "k_p"),
        (["--controller", "force", "--gain", "k_p=-1"], "k_p"),
        (["--controller", "force", "--x0", "1,2,3"], "--x0"),
        (["--controller", "force", "--x0", "a,b,c,d,e,f"], "--x0"),
        (["--controller", "force", "--x0", "0,0,nan,0,0,0"], "--x0"),
        (["--controller", "force", "--ps", "-5"], "--ps"),
        (["--controller", "force", "--contact-at", "0.5"], "--contact-at"),
        (["--controller", "force", "--duration", "0"], "duration"),
    ],
)
def test_bad_input_exits_2_with_one_line(
    capsys: pytest.CaptureFixture[str], argv: list[str], message: str
) -> None:
    assert main(["rig", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err
    assert len(err.splitlines()) == 1
    assert "Traceback" not in err


def test_unknown_controller_is_bad_input() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "hapto_sim.cli", "rig", "--controller", "pid"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert "invalid choice: 'pid'" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_out_and_plot_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    npz, png = tmp_path / "run.npz", tmp_path / "fig.png"
    argv = ["rig", "--controller", "force", "--input", "sine", "--duration", "1.5"]
    assert main([*argv, "--out", str(npz), "--plot", str(png)]) == 0
    with np.load(npz) as data:
        assert set(data.files) == {
            "t", "xs", "xs_dot", "PL", "xsp", "xm", "xm_dot", "u", "Fm", "Fh", "Fl", "V",
        }  # fmt: skip
        assert data["t"].shape == (1501,)
        assert np.all(np.isfinite(data["V"]))
    assert png.stat().st_size > 20_000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "wrote plot" in capsys.readouterr().out


def test_every_subcommand_has_help() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "hapto_sim.cli", "rig", "--help"], capture_output=True, text=True
    )
    assert proc.returncode == 0
    assert "--allow-unstable" in proc.stdout and "(5.40)" in proc.stdout
