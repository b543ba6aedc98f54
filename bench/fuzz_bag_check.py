"""Fuzz `driveline bag replay --check` with random bit flips in copies of the reference bags.

    .venv/bin/python bench/fuzz_bag_check.py [--trials 240] [--seed 9] [BAG ...]

Each trial copies one reference bag (round robin), flips one random bit of its .mcap
(9 trials in 10) or of its metadata.yaml, and runs the same check as the CLI
(`check_bag`). Every flip changes the content, so the only acceptable outcome is an
error saying "corrupted" (exit 2 on the command line): a PASS, or a FAIL reported as a
regression, counts against it. Exit status 1 if any trial was not "corrupted".
"""
from __future__ import annotations

import argparse
import random
import shutil
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from ros_driveline.bag import check_bag  # noqa: E402
from ros_driveline.bag.errors import BagError  # noqa: E402


def trial(src: Path, work: Path, rnd: random.Random) -> tuple[str, str]:
    b = work / src.name
    if b.exists():
        shutil.rmtree(b)
    shutil.copytree(src, b)
    target = next(b.glob("*.mcap")) if rnd.random() < 0.9 else b / "metadata.yaml"
    data = bytearray(target.read_bytes())
    pos, bit = rnd.randrange(len(data)), rnd.randrange(8)
    data[pos] ^= 1 << bit
    target.write_bytes(bytes(data))
    where = f"{src.name}/{target.name} byte {pos} bit {bit}"
    try:
        res = check_bag(b)
    except (BagError, ValueError) as exc:
        return ("corrupted" if "corrupted" in str(exc) else "other error"), f"{where}: {exc}"
    return ("PASS" if res.ok else "FAIL (regression)"), where


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bags", nargs="*", type=Path)
    ap.add_argument("--trials", type=int, default=240)
    ap.add_argument("--seed", type=int, default=9)
    args = ap.parse_args()
    bags = args.bags or sorted(d for d in (REPO / "bags").iterdir() if (d / "metadata.yaml").exists())
    rnd = random.Random(args.seed)
    counts: Counter = Counter()
    bad: list[str] = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="fuzz_bags_") as tmp:
        for k in range(args.trials):
            outcome, where = trial(bags[k % len(bags)], Path(tmp), rnd)
            counts[outcome] += 1
            if outcome != "corrupted":
                bad.append(f"{outcome}: {where}")
    wall = time.perf_counter() - t0
    print(f"{args.trials} trials on {len(bags)} bags (seed {args.seed}) in {wall:.1f} s: "
          + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    print(f"PASS on changed content: {counts['PASS']}")
    for line in bad:
        print("  " + line)
    return 0 if not bad else 1


if __name__ == "__main__":
    sys.exit(main())
