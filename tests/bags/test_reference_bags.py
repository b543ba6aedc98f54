"""CI gate: every reference bag under bags/ replays with --check against the current
sim_core. A physics change that moves a peak beyond tolerance turns this red until the
bag is regenerated on purpose (bags/README.md: `driveline bag make --all --update`)."""
from __future__ import annotations

from pathlib import Path

import pytest

from ros_driveline.bag import REFERENCE, check_bag, check_report
from ros_driveline.bag.cli import expand_bags

BAGS = Path(__file__).resolve().parents[2] / "bags"
MAX_BAG_BYTES = 4_000_000  # "small": 7 s of every output at 1 kHz is ~2.4 MB with zstd chunks


def reference_bags() -> list[Path]:
    return expand_bags([str(BAGS)]) if BAGS.is_dir() else []


def test_reference_set_is_complete():
    names = {p.name.removesuffix(".mcap") for p in reference_bags()}
    missing = set(REFERENCE) - names
    assert not missing, f"reference bags missing from bags/: {sorted(missing)} (make them: driveline bag make --all)"


@pytest.mark.parametrize("bag", reference_bags(), ids=lambda p: p.name)
def test_reference_bag_replays_within_tolerance(bag):
    res = check_bag(bag)
    assert res.comparison.mode == "strict"
    assert res.ok, "\n" + check_report(res)
    size = sum(f.stat().st_size for f in bag.rglob("*") if f.is_file()) if bag.is_dir() else bag.stat().st_size
    assert size < MAX_BAG_BYTES
