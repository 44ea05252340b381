"""IK sets around the table: the analytic fast path, the Drake-program reference, manipulability.

Run: ``.venv/bin/python examples/01_ik_sets.py``
"""

import numpy as np

from drake_mm.config import load_scenario
from drake_mm.ik_set import IkSetSolver, drake_program_ik_set
from drake_mm.kinematics import Kinematics
from drake_mm.station import make_station


def main() -> None:
    station = make_station(load_scenario())
    solver = IkSetSolver(station)
    kin = Kinematics(station)
    print("|IK| per grasp for base poses facing the object at 1 m, around the table:")
    for bearing_deg in range(0, 360, 45):
        b = np.deg2rad(bearing_deg)
        base_pose = (np.cos(b), np.sin(b), b + np.pi)  # 1 m from the object, facing it
        ik = solver.compute(base_pose, object_pose=(0.0, 0.0, 0.0))
        best = max((kin.manipulability(q) for q in ik.all_solutions()), default=0.0)
        per_grasp = ", ".join(f"{g.name}={len(g.solutions)}" for g in ik.grasps)
        print(
            f"  bearing {bearing_deg:3d} deg: |IK| = {ik.count:2d} ({per_grasp}); "
            f"best manipulability {best:.4f}"
        )

    base_pose = (-0.95, 0.0, 0.0)
    fast = solver.compute(base_pose)
    ref = drake_program_ik_set(station, base_pose, solver=solver)
    print(
        f"\nbase pose {base_pose}: analytic |IK| = {fast.count}, "
        f"Drake InverseKinematics programs |IK| = {ref.count}"
    )
    for g in fast.grasps:
        for r in g.rejected[:2]:
            print(f"  {g.name} rejected: {r.reason}")


if __name__ == "__main__":
    main()
