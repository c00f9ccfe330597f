"""Where the package's data (config/, urdf/) lives.

Looked up in this order:
1. ``UMVIC_ROS_SHARE`` (a directory holding ``config/`` and ``urdf/``), for tests and overrides;
2. the source tree beside this package (a checkout, or an editable install);
3. the ament index (``colcon build`` / ``ros2 run`` on a robot PC);
4. ``<sys.prefix>/share/umvic_ros`` (a plain ``pip install``, where setup.py put data_files).
"""

from __future__ import annotations

import os
import sys
from functools import lru_cache
from pathlib import Path

PACKAGE = "umvic_ros"


def _is_share(p: Path) -> bool:
    return (p / "config").is_dir() and (p / "urdf").is_dir()


@lru_cache(maxsize=None)
def share_dir() -> Path:
    """The directory that holds ``config/`` and ``urdf/``, found in the order of the module
    docstring (cached for the process).

    Raises:
        FileNotFoundError: ``UMVIC_ROS_SHARE`` is set but lacks them, or no location has them.
    """
    env = os.environ.get("UMVIC_ROS_SHARE")
    if env:
        p = Path(env)
        if not _is_share(p):
            raise FileNotFoundError(f"UMVIC_ROS_SHARE={env} has no config/ and urdf/")
        return p
    src = Path(__file__).resolve().parent.parent
    if _is_share(src):
        return src
    try:  # robot PC: colcon install space
        from ament_index_python.packages import get_package_share_directory

        p = Path(get_package_share_directory(PACKAGE))
        if _is_share(p):
            return p
    except Exception:  # ament_index not installed, or package not indexed
        pass
    p = Path(sys.prefix) / "share" / PACKAGE
    if _is_share(p):
        return p
    raise FileNotFoundError(
        "cannot find umvic_ros config/ and urdf/: set UMVIC_ROS_SHARE or install the package"
    )


def config_path(*parts: str) -> Path:
    """The path of a file under ``config/``, e.g. ``config_path('sea_arm.yaml')`` (not checked
    for existence). Raises ``FileNotFoundError`` as ``share_dir``."""
    return share_dir().joinpath("config", *parts)


def urdf_path(name: str = "baxter_left_arm.urdf") -> Path:
    """The path of a file under ``urdf/`` (default: the Baxter left arm; not checked for
    existence). Raises ``FileNotFoundError`` as ``share_dir``."""
    return share_dir() / "urdf" / name
