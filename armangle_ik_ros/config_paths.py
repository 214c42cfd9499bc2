"""Where the shipped config/ folder lives, for a source tree, a pip install and a colcon install."""
from __future__ import annotations

import os
import sys
from pathlib import Path

PACKAGE = "armangle_ik_ros"


def config_dir() -> Path:
    """Return the folder holding arms/*.yaml, ik_node.yaml and mrj_style.dbc.

    Order: $ARMANGLE_IK_CONFIG, the source tree next to this package, the ament share folder
    (colcon), then <prefix>/share/armangle_ik_ros/config (pip puts data_files there).
    """
    candidates = []
    env = os.environ.get("ARMANGLE_IK_CONFIG")
    if env:
        candidates.append(Path(env))
    candidates.append(Path(__file__).resolve().parent.parent / "config")
    try:  # ament_index_python exists on ROS machines and in the PyPI ROS wheels
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory(PACKAGE)) / "config")
    except Exception:  # noqa: BLE001 - not a ROS install, or the package is not in the index
        pass
    candidates.append(Path(sys.prefix) / "share" / PACKAGE / "config")
    for path in candidates:
        if (path / "arms").is_dir():
            return path
    raise FileNotFoundError(
        f"cannot find the {PACKAGE} config folder; looked in: " + ", ".join(str(p) for p in candidates)
        + ". Set ARMANGLE_IK_CONFIG to the folder that holds arms/*.yaml."
    )
