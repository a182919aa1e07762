"""The compiled extensions' loader (:mod:`hapto_sim.native`): a stale build is refused."""

from __future__ import annotations

from pathlib import Path

import pytest

from hapto_sim import native
from hapto_sim.tasks import predicates
from hapto_sim.teleop import fast_step


def test_a_built_library_with_its_layout_loads() -> None:
    lib = native.load_extension(
        predicates.__file__, "_judge", "hapto_judge_layout", predicates._JUDGE_LAYOUT
    )
    assert lib.hapto_judge_layout() == predicates._JUDGE_LAYOUT


def test_another_layout_is_refused_naming_the_file_and_the_fix() -> None:
    with pytest.raises(OSError, match=r"_judge.*has layout .*rebuild it"):
        native.load_extension(
            predicates.__file__, "_judge", "hapto_judge_layout", predicates._JUDGE_LAYOUT + 1
        )
    assert fast_step._load() is not None  # the indexed form, with the sizes it was written for
    sizes = tuple(fast_step._lib.hapto_fast_layout(i) for i in range(12))
    with pytest.raises(OSError, match=r"_fast_step.*has layout .*fast_step\.py expects"):
        native.load_extension(
            fast_step.__file__, "_fast_step", "hapto_fast_layout", (*sizes[:11], 2)
        )


def test_a_missing_library_names_the_file_and_the_fix(tmp_path: Path) -> None:
    module = str(tmp_path / "module.py")
    with pytest.raises(OSError, match=r"no _judge.* next to .*pip install -e \."):
        native.load_extension(module, "_judge", "hapto_judge_layout", 1)
