"""The UDP transport (teleop/protocol.py, teleop/udp.py, hapto-sim slave, examples/udp_master.py)
on localhost only."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hapto_sim.exceptions import InvalidInput
from hapto_sim.teleop.protocol import (
    HEADER,
    KIND_MASTER,
    KIND_SLAVE,
    MASTER_PAYLOAD,
    SLAVE_PAYLOAD,
    Header,
    MasterMessage,
    SlaveMessage,
    decode,
    encode,
)
from hapto_sim.teleop.udp import UdpPeer, parse_address

ROOT = Path(__file__).resolve().parents[1]


def test_packet_layout_and_round_trip() -> None:
    assert (HEADER.size, MASTER_PAYLOAD.size, SLAVE_PAYLOAD.size) == (28, 92, 100)
    m = MasterMessage((0.01, 0.0, -0.5), (0.1, 0.2, 0.3), (0.4, 0.0, 0.0), 3, 0.25, 1e-3)
    data = encode(Header(KIND_MASTER, 7, 12.5, 12.25), m)
    assert len(data) == 120 and data[:4] == b"HSIM"
    assert data[8:12] == (7).to_bytes(4, "big")  # network byte order
    assert decode(data) == (Header(KIND_MASTER, 7, 12.5, 12.25), m)
    s = SlaveMessage((0.02, 0, 0), (-0.04, 0, 0), (4100.0, 0, 0), 6.5e6, 1, -0.1, 2e-4)
    assert decode(encode(Header(KIND_SLAVE, 2**32 + 1, 1.0, 0.0), s))[0].seq == 1
    assert decode(encode(Header(KIND_SLAVE, 1, 1.0, 0.0), s))[1] == s
    for bad in (b"", b"XXXX" + data[4:], data[:-1]):
        with pytest.raises(InvalidInput):
            decode(bad)


def test_peer_counts_loss_and_reordering() -> None:
    """Sequence gaps are losses; a late packet fills its gap and counts as out of order."""
    with UdpPeer(KIND_SLAVE, bind=("127.0.0.1", 0)) as rx, UdpPeer(KIND_MASTER) as tx:
        msg = MasterMessage((0.0, 0, 0), (0.0, 0, 0), (0.0, 0, 0))
        for seq in (0, 1, 3, 4, 2, 6):
            tx.sock.sendto(encode(Header(KIND_MASTER, seq, time.monotonic(), 0.0), msg), rx.address)
        time.sleep(0.05)
        got, fresh = rx.receive()
        s = rx.received.as_dict()
        assert fresh and got == msg
        assert (s["received"], s["out_of_order"], s["lost"]) == (6, 1, 1)  # 5 never came
        assert rx.peer == tx.address
        assert rx.receive() == (msg, False)  # held, not fresh


def test_parse_address() -> None:
    assert parse_address("127.0.0.1:47000") == ("127.0.0.1", 47000)
    assert parse_address("127.0.0.1:0", any_port=True) == ("127.0.0.1", 0)
    for bad in ("47000", "host:x", "127.0.0.1:0", "127.0.0.1:70000"):
        with pytest.raises(InvalidInput):
            parse_address(bad)


def _slave_and_master(
    slave_args: list[str], master_args: list[str]
) -> tuple[subprocess.CompletedProcess[str], int, str]:
    """``hapto-sim slave --listen 127.0.0.1:0 SLAVE_ARGS --json`` and the example master on
    the port it prints: (the master's run, the slave's exit code, the slave's stdout)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    slave = subprocess.Popen(
        [sys.executable, "-m", "hapto_sim.cli", "slave", "--listen", "127.0.0.1:0", *slave_args,
         "--json", "--wait", "60", "--duration", "60"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    try:
        line = slave.stderr.readline()
        port = int(re.search(r"listening on 127\.0\.0\.1:(\d+)", line).group(1))
        master = subprocess.run(
            [sys.executable, str(ROOT / "examples" / "udp_master.py"),
             "--connect", f"127.0.0.1:{port}", *master_args],
            capture_output=True, text=True, env=env, timeout=120,
        )  # fmt: skip
        out, _ = slave.communicate(timeout=60)
    finally:
        if slave.poll() is None:
            slave.kill()
            slave.wait()
    return master, slave.returncode, out


def test_slave_and_master_processes_for_10_s_at_1_khz() -> None:
    """Two processes on 127.0.0.1: the rig slave and the example master, 10 s at 1 kHz."""
    master, slave_code, out = _slave_and_master(["--rig"], ["--duration", "10"])
    assert master.returncode == 0, master.stderr
    assert slave_code == 0
    report = json.loads(out)
    counts = re.search(
        r"sent (\d+), received (\d+), lost (\d+), out of order (\d+)", master.stdout
    ).groups()
    m_sent, m_recv, m_lost, m_ooo = map(int, counts)
    s_sent, s_in = report["link"]["sent"], report["link"]["incoming"]
    print(f"master sent {m_sent} received {m_recv}; slave sent {s_sent} received {s_in}")
    assert m_sent == 10_001  # 10,000 periods and the goodbye
    # every master packet is accounted for; loopback drops only when the slave stalls longer
    # than its receive buffer holds (a machine under heavy load)
    assert s_in["received"] + s_in["lost"] == 10_000
    assert s_in["lost"] <= 0.05 * 10_000
    assert report["ended_by"] == "bye"
    # the slave answers every period it ran; on a loaded machine it runs late and catches up,
    # so its last answers may still be on their way when the master stops
    assert m_recv >= 0.95 * (s_sent - 1)
    assert s_sent >= 0.8 * 10_000 and m_lost <= 0.05 * s_sent and m_ooo == 0
    assert 0.0 < s_in["delay_mean"] < 0.5


def test_arm_task_slave_and_scripted_master_processes(tmp_path: Path) -> None:
    """``slave --task`` and ``udp_master.py --task`` on 127.0.0.1 for 2 s: the task's session
    runs on the master's packets, its log replays identically; the master stops early, so the
    task ends unfinished (exit 1) with its real reason."""
    from hapto_sim.session import replay_log

    task = ROOT / "tasks" / "c_pull_upper_pin.toml"
    master, slave_code, out = _slave_and_master(
        ["--task", str(task), "--out", str(tmp_path)], ["--task", str(task), "--duration", "2"]
    )
    assert master.returncode == 0, master.stderr
    assert slave_code == 1  # the task was not finished in 2 s
    report = json.loads(out)
    print(master.stdout.strip())
    sent = int(re.search(r"sent (\d+)", master.stdout).group(1))
    assert sent == 2001  # 2,000 periods and the goodbye
    inc = report["link"]["incoming"]
    assert inc["received"] + inc["lost"] == 2000 and report["ended_by"] == "bye"
    entry = report["task"]
    assert report["periods"] > 0 and entry["duration"] == pytest.approx(report["periods"] * 1e-3)
    assert entry["completed"] is False and entry["failure_reason"].startswith("pin_out")
    assert "task not passed" in master.stdout
    again = replay_log(entry["log"])
    assert again.identical and again.reproduced is True
