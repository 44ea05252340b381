# Default drake-mm scene: table at the world origin, object on its top centre, mobile base with
# the UR5e mounted at (+0.30, 0, 0.35) in the base frame and the gripper on the flange.
directives:
- add_model:
    name: table
    file: package://drake_mm_models/table.urdf
- add_weld:
    parent: world
    child: table::table
- add_model:
    name: object
    file: package://drake_mm_models/object.urdf
- add_weld:
    parent: table::table_top
    child: object::support
- add_model:
    name: mobile_base
    file: package://drake_mm_models/mobile_base.urdf
- add_model:
    name: ur5e
    file: package://drake_mm_models/ur5e.urdf
- add_weld:
    parent: mobile_base::arm_mount
    child: ur5e::ur_base
- add_model:
    name: gripper
    file: package://drake_mm_models/gripper.urdf
- add_weld:
    parent: ur5e::tool0
    child: gripper::gripper_base
