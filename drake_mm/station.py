"""The one station builder: MultibodyPlant + SceneGraph of the mobile UR5e scene.

Every later part (IK sets, IRM, planners, the stepped scene, the gymnasium environment) consumes
the :class:`Station` built here. Meshcat is an optional argument, never a global.

Named frames (``Station.frames``): ``world``, ``base`` (B, footprint centre on the floor),
``arm_base`` (A, UR5e DH frame 0), ``flange`` (F, DH frame 6 / tool0), ``tcp`` (T, 0.15 m beyond
the flange), ``object`` (O, bottom-face centre), ``table_top``, and one ``grasp_<name>`` frame per
configured grasp (attached to the object).
"""

import dataclasses as dc

import numpy as np
from pydrake.geometry import (
    Box,
    CollisionFilterDeclaration,
    GeometryId,
    GeometrySet,
    Meshcat,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    Role,
    SceneGraph,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import LoadModelDirectives, Parser, ProcessModelDirectives
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.multibody.tree import BodyIndex, FixedOffsetFrame, Frame, ModelInstanceIndex
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.visualization import AddFrameTriadIllustration

from drake_mm.config import GraspConfig, Scenario
from drake_mm.models import add_package, models_dir

ARM_LINKS = (
    "ur_base",
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
)
ARM_JOINTS = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
# Bodies whose geometries overlap by construction (neighbours along the chain, the welded
# gripper, the arm's foot on the base top, the object standing on the table); collisions
# inside each group are not checked.
_FILTER_GROUPS = (
    (
        ("ur5e", "ur_base"),
        ("ur5e", "shoulder_link"),
        ("ur5e", "upper_arm_link"),
        ("mobile_base", "base_link"),
    ),
    (("ur5e", "shoulder_link"), ("ur5e", "upper_arm_link"), ("ur5e", "forearm_link")),
    (("ur5e", "forearm_link"), ("ur5e", "wrist_1_link"), ("ur5e", "wrist_2_link")),
    (
        ("ur5e", "wrist_1_link"),
        ("ur5e", "wrist_2_link"),
        ("ur5e", "wrist_3_link"),
        ("gripper", "gripper_base"),
    ),
    (("table", "table"), ("object", "object")),
)


def grasp_rotation(grasp: GraspConfig) -> np.ndarray:
    """R_OG of a grasp: z_G along the approach, y_G along the finger closing direction."""
    z = np.asarray(grasp.approach, dtype=float)
    y = np.asarray(grasp.closing, dtype=float)
    z /= np.linalg.norm(z)
    y /= np.linalg.norm(y)
    return np.column_stack([np.cross(y, z), y, z])


def grasp_transform(grasp: GraspConfig) -> RigidTransform:
    """X_OG of a grasp (TCP frame G in the object frame O)."""
    return RigidTransform(RotationMatrix(grasp_rotation(grasp)), np.asarray(grasp.p_OG, float))


@dc.dataclass
class Station:
    """What :func:`make_station` built. Arrays of generalized positions use the plant's order.

    Attributes:
        scenario: The scenario the station was built from.
        diagram: Diagram holding ``plant`` and ``scene_graph`` (and a Meshcat visualizer).
        plant: The MultibodyPlant (finalized).
        scene_graph: Its SceneGraph.
        meshcat: The Meshcat passed in, or None.
        frames: Named frames (see the module docstring).
        base_q: Indices of (x, y, yaw) of B in W inside q, shape (3,).
        arm_q: Indices of the six UR5e joints inside q, shape (6,).
        object_q: Indices of (x, y, yaw) of O on the table top inside q, shape (3,).
        X_BA: Arm base A in the base frame B.
        X_FT: TCP T in the flange frame F.
        X_OG: Grasp frames in the object frame, one per grasp (same order as scenario.grasps).
        X_WTop: Table-top frame in the world.
        table_radius: Radius of the cylindrical table (m), read from its collision geometry.
        footprint: (length, width, height) of the base collision box (m).
        arm_lower, arm_upper: Arm joint limits (rad), shape (6,).
        geometry_group: Collision-geometry id -> one of "base", "arm", "table", "object".
        geometry_body: Collision-geometry id -> "model::body" name.
        object_radius: The largest horizontal distance (m) of a point of the object's
            collision geometry from its yaw axis (the object frame's z): how far a point of
            the object moves, at most, per radian the object turns.
    """

    scenario: Scenario
    diagram: Diagram
    plant: MultibodyPlant
    scene_graph: SceneGraph
    meshcat: Meshcat | None
    frames: dict[str, Frame]
    base_q: np.ndarray
    arm_q: np.ndarray
    object_q: np.ndarray
    X_BA: RigidTransform
    X_FT: RigidTransform
    X_OG: list[RigidTransform]
    X_WTop: RigidTransform
    table_radius: float
    footprint: tuple[float, float, float]
    arm_lower: np.ndarray
    arm_upper: np.ndarray
    geometry_group: dict[GeometryId, str]
    geometry_body: dict[GeometryId, str]
    object_radius: float
    visualizer: MeshcatVisualizer | None = None
    meshcat_prefix: str = "visualizer"

    @property
    def grasp_names(self) -> list[str]:
        return [g.name for g in self.scenario.grasps]

    def full_q(self, base_pose, q_arm, object_pose=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Generalized positions of the plant from base pose, arm angles and object pose."""
        q = np.zeros(self.plant.num_positions())
        q[self.base_q] = base_pose
        q[self.arm_q] = q_arm
        q[self.object_q] = object_pose
        return q


def _horizontal_radius(inspector, gid: GeometryId) -> float:
    """The largest horizontal distance (m) of a point of a box collision geometry from the z
    axis of its body's frame (a box's farthest points are corners)."""
    shape, X_BG = inspector.GetShape(gid), inspector.GetPoseInFrame(gid)
    if not isinstance(shape, Box):
        raise ValueError(f"the object's collision geometry must be boxes, got a {shape}")
    corners = np.array(np.meshgrid(*[[-h, h] for h in shape.size() / 2])).reshape(3, -1)
    return float(np.hypot(*(X_BG.multiply(corners)[:2])).max())


def _instance(plant: MultibodyPlant, name: str) -> ModelInstanceIndex:
    return plant.GetModelInstanceByName(name)


def make_station(
    scenario: Scenario,
    meshcat: Meshcat | None = None,
    *,
    illustrate_frames: bool = True,
    prefix: str = "visualizer",
    time_step: float = 0.0,
    builder: DiagramBuilder | None = None,
) -> Station:
    """Builds the plant, scene graph and (optionally) Meshcat visualizer of the scene.

    Args:
        scenario: The scenario (model directives and grasps are read from it).
        meshcat: If given, grasp frames are drawn as triads and the geometry is drawn in it:
            a live Meshcat gets a MeshcatVisualizer; a
            :class:`~drake_mm.viz.static_meshcat.StaticMeshcat` (no server) is drawn by
            :meth:`~drake_mm.viz.static_meshcat.StaticMeshcat.publish_station`.
        illustrate_frames: Draw grasp, TCP and arm-base triads when ``meshcat`` is given.
        prefix: Meshcat path of the visualizer below ``/drake`` (several stations can share
            one Meshcat under different prefixes).
        time_step: The plant's time step (s); 0 (default) is a continuous plant.
        builder: Add the plant and scene graph to this builder and leave building it to the
            caller (who then sets ``Station.diagram``; :mod:`drake_mm.sim` adds its
            controllers so); default a builder of its own, built here.

    Returns:
        The finalized :class:`Station`.
    """
    own_builder = builder is None
    builder = DiagramBuilder() if builder is None else builder
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=time_step)
    parser = Parser(plant)
    add_package(parser)
    directives_url = scenario.directives
    if directives_url.startswith("package://"):
        try:
            directives_file = parser.package_map().ResolveUrl(directives_url)
        except RuntimeError as e:
            from drake_mm.config import ScenarioError

            msg = " ".join(str(e).split())[:300]
            raise ScenarioError(f"scenario: directives {directives_url!r}: {msg}") from None
    else:
        directives_file = directives_url
    try:
        ProcessModelDirectives(LoadModelDirectives(directives_file), plant, parser)
    except RuntimeError as e:  # unknown package, missing file, bad model: name it
        from drake_mm.config import ScenarioError

        msg = " ".join(str(e).split())[:300]
        raise ScenarioError(f"scenario: directives {scenario.directives!r}: {msg}") from None

    obj = plant.GetBodyByName("object", _instance(plant, "object"))
    grasp_frames = []
    for g in scenario.grasps:
        grasp_frames.append(
            plant.AddFrame(
                FixedOffsetFrame(f"grasp_{g.name}", obj.body_frame(), grasp_transform(g))
            )
        )
    plant.Finalize()

    frames = {
        "world": plant.world_frame(),
        "base": plant.GetFrameByName("base_link", _instance(plant, "mobile_base")),
        "arm_base": plant.GetFrameByName("ur_base", _instance(plant, "ur5e")),
        "flange": plant.GetFrameByName("tool0", _instance(plant, "ur5e")),
        "tcp": plant.GetFrameByName("tcp", _instance(plant, "gripper")),
        "object": obj.body_frame(),
        "table_top": plant.GetFrameByName("table_top", _instance(plant, "table")),
    }
    for g, f in zip(scenario.grasps, grasp_frames):
        frames[f"grasp_{g.name}"] = f

    if meshcat is not None:
        if illustrate_frames:
            for name in ["tcp", "arm_base"]:
                AddFrameTriadIllustration(
                    scene_graph=scene_graph, frame=frames[name], length=0.1, radius=0.004
                )
            for f in grasp_frames:
                AddFrameTriadIllustration(
                    scene_graph=scene_graph, frame=f, length=0.06, radius=0.003
                )
    visualizer = None
    if isinstance(meshcat, Meshcat):
        visualizer = MeshcatVisualizer.AddToBuilder(
            builder,
            scene_graph,
            meshcat,
            MeshcatVisualizerParams(role=Role.kIllustration, prefix=prefix),
        )

    # Collision filters and geometry bookkeeping.
    inspector = scene_graph.model_inspector()
    geometry_group: dict[GeometryId, str] = {}
    geometry_body: dict[GeometryId, str] = {}
    group_of_model = {
        "mobile_base": "base",
        "ur5e": "arm",
        "gripper": "arm",
        "table": "table",
        "object": "object",
    }
    for i in range(plant.num_bodies()):
        body = plant.get_body(BodyIndex(i))
        model = plant.GetModelInstanceName(body.model_instance())
        for gid in plant.GetCollisionGeometriesForBody(body):
            geometry_group[gid] = group_of_model[model]
            geometry_body[gid] = f"{model}::{body.name()}"
    manager = scene_graph.collision_filter_manager()
    for group in _FILTER_GROUPS:
        bodies = [plant.GetBodyByName(b, _instance(plant, m)) for m, b in group]
        ids = [gid for b in bodies for gid in plant.GetCollisionGeometriesForBody(b)]
        manager.Apply(CollisionFilterDeclaration().ExcludeWithin(GeometrySet(ids)))

    table_body = plant.GetBodyByName("table", _instance(plant, "table"))
    table_shape = inspector.GetShape(plant.GetCollisionGeometriesForBody(table_body)[0])
    base_body = plant.GetBodyByName("base_link", _instance(plant, "mobile_base"))
    base_shape = inspector.GetShape(plant.GetCollisionGeometriesForBody(base_body)[0])

    object_ids = plant.GetCollisionGeometriesForBody(obj)
    object_radius = max(_horizontal_radius(inspector, gid) for gid in object_ids)

    context = plant.CreateDefaultContext()
    arm_joints = [plant.GetJointByName(j, _instance(plant, "ur5e")) for j in ARM_JOINTS]
    base_joint = plant.GetJointByName("base_planar", _instance(plant, "mobile_base"))
    object_joint = plant.GetJointByName("object_planar", _instance(plant, "object"))
    start = base_joint.position_start()
    ostart = object_joint.position_start()
    return Station(
        scenario=scenario,
        diagram=builder.Build() if own_builder else None,  # type: ignore[arg-type]
        plant=plant,
        scene_graph=scene_graph,
        meshcat=meshcat,
        frames=frames,
        base_q=np.arange(start, start + 3),
        arm_q=np.array([j.position_start() for j in arm_joints]),
        object_q=np.arange(ostart, ostart + 3),
        X_BA=plant.CalcRelativeTransform(context, frames["base"], frames["arm_base"]),
        X_FT=plant.CalcRelativeTransform(context, frames["flange"], frames["tcp"]),
        X_OG=[grasp_transform(g) for g in scenario.grasps],
        X_WTop=plant.CalcRelativeTransform(context, frames["world"], frames["table_top"]),
        table_radius=float(table_shape.radius()),
        footprint=(
            float(base_shape.width()),
            float(base_shape.depth()),
            float(base_shape.height()),
        ),
        arm_lower=np.array([j.position_lower_limits()[0] for j in arm_joints]),
        arm_upper=np.array([j.position_upper_limits()[0] for j in arm_joints]),
        geometry_group=geometry_group,
        geometry_body=geometry_body,
        object_radius=object_radius,
        visualizer=visualizer,
        meshcat_prefix=prefix,
    )


__all__ = [
    "ARM_JOINTS",
    "ARM_LINKS",
    "Station",
    "grasp_rotation",
    "grasp_transform",
    "make_station",
    "models_dir",
]
