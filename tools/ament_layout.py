#!/usr/bin/env python3
"""Give an editable venv the ament layout that `ros2 run` / `ros2 launch` resolve.

`pip install -e` installs no data files, so the README's .venv lacks what a
non-editable install has (pyproject.toml [tool.setuptools.data-files]):
    share/ament_index/resource_index/packages/ros_driveline   (marker)
    share/ros_driveline/{package.xml, launch/, config/, urdf/}
    lib/ros_driveline/driveline_node                          (forwards to bin/driveline_node)
This writes them as symbolic links into the working tree (edits show at once);
with AMENT_PREFIX_PATH=<venv>, `ros2 run ros_driveline driveline_node` then works.

    python3 tools/ament_layout.py VENV
"""
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = "ros_driveline"
LINKS = {  # path in the venv -> path in the working tree
    f"share/ament_index/resource_index/packages/{PKG}": f"resource/{PKG}",
    f"share/{PKG}/package.xml": "package.xml",
    f"share/{PKG}/launch": "launch",
    f"share/{PKG}/config": "config",
    f"share/{PKG}/urdf": "urdf",
    f"lib/{PKG}/driveline_node": "resource/lib/driveline_node",
}


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__.strip().splitlines()[-1].strip(), file=sys.stderr)
        return 2
    venv = Path(argv[1]).resolve()
    for rel, target in LINKS.items():
        dst, src = venv / rel, ROOT / target
        dst.parent.mkdir(parents=True, exist_ok=True)
        if dst.is_symlink() and Path(os.readlink(dst)) == src:
            continue
        if dst.is_symlink() or dst.is_file():
            dst.unlink()
        elif dst.exists():
            continue  # a real directory from a non-editable install: leave it
        dst.symlink_to(src)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
