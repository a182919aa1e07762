"""The arm over the link (TeleopConfig.link): the slave command crosses the link model, the
fixtures stay on the master side."""

from __future__ import annotations

import numpy as np
import pytest

from hapto_sim.teleop import TeleopConfig, TeleopLoop, compile_work_scene
from hapto_sim.teleop.link import THESIS_LINK, LinkParams
from hapto_sim.virtual_fixtures import GuidanceFixture, LinePath

CFG = TeleopConfig()
START = np.array(CFG.start_tip)
LINE_VECTOR = np.array([0.25, -0.15, 0.0])
LINE = LinePath(START, START + LINE_VECTOR)
N = 2500


def _run(link: LinkParams | None):
    hand_t = np.clip((np.arange(N) * 1e-3 - 0.2) / 1.5, 0.0, 1.0)
    hand = CFG.mapping.to_master(START + np.outer(hand_t, LINE_VECTOR))
    loop = TeleopLoop(
        compile_work_scene("hook"),
        GuidanceFixture(LINE),
        config=TeleopConfig(link=link),
    )
    try:
        rec = loop.run(hand)
        return rec, loop.link
    finally:
        loop.close()


@pytest.fixture(scope="module")
def runs():
    return {
        "none": _run(None),
        "thesis": _run(THESIS_LINK),
        "100ms": _run(LinkParams(delay=0.1)),
    }


def test_thesis_link_matches_no_link_within_noise(runs) -> None:
    (a, no_link), (b, link) = runs["none"], runs["thesis"]
    assert no_link is None
    diff = np.linalg.norm(a.tip - b.tip, axis=1)
    err = np.linalg.norm(a.tip_error, axis=1)
    # a period of delay and 5 % of commands held: small beside the loop's own tracking error
    # (measured with the scheduled first gains: difference RMS 1.45 mm, max 6.1 mm at the stop;
    # tracking error RMS 6.4 mm, max 11.8 mm)
    assert np.sqrt(np.mean(diff**2)) < 0.35 * np.sqrt(np.mean(err**2))
    assert diff.max() < 0.75 * err.max()
    assert diff[-1] < 2e-3
    # the master side (stylus, fixture force) is untouched by the link: same to the bit
    np.testing.assert_array_equal(a.master, b.master)
    np.testing.assert_array_equal(a.force, b.force)
    s = link.stats()["master_to_slave"]
    assert s["sent"] == N and s["lost"] > 0


def test_delayed_command_lags_the_master_by_the_delay(runs) -> None:
    (a, _), (c, link) = runs["none"], runs["100ms"]
    # the slave's desired tip is the master's command of 100 periods before
    np.testing.assert_allclose(c.desired_tip[300:], a.desired_tip[200:-100], atol=1e-9)
    assert link.stats()["master_to_slave"]["delay_mean"] == pytest.approx(0.1)
    assert np.linalg.norm(c.tip[-1] - a.tip[-101]) < 3e-3  # the same motion, 100 ms later
