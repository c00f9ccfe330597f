"""`make demo`: the main demonstration.

Until the controller and simulator land this prints the robot description the package is
built on (what every other part reads).
"""

from __future__ import annotations

import argparse

import numpy as np

from umvic_ros.model import ArmModel


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="out/demo")
    ap.parse_args(argv)
    arm = ArmModel()
    q0 = np.zeros(arm.n)
    print(f"URDF: {arm.urdf_path}")
    print(f"joints: {', '.join(arm.joint_names)}")
    print(f"K [Nm/rad]: {arm.sea.K}")
    print(f"left_hand at q=0 [m]: {np.round(arm.frame_pose(q0)[0], 6)}")
    print(f"g(0) [Nm]: {np.round(arm.gravity(q0), 3)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
