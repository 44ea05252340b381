"""The simulation Diagram: the mobile UR5e in a discrete MultibodyPlant, tracking a method's
commands through acceleration-limited references, with a noisy pose sensor and a contact
monitor, advanced by Drake's Simulator.

::

    sensor (PoseSensor) --estimate--> controller (ControlStep: a method) --command-->
    reference (MotionReference) --desired state, acceleration--> TrackingLaw (PD)
    --acceleration--> InverseDynamics --generalized force--> plant (MultibodyPlant, discrete)
    --state--> sensor, controller, reference, TrackingLaw, InverseDynamics;
    scene graph --query--> monitor (ContactMonitor)

The plant is the station's (:func:`drake_mm.station.make_station` with the scenario's
``sim.time_step``): the base's planar joint and the arm's joints are driven by computed
torque on the whole plant (Drake's ``InverseDynamics`` of a PD law critically damped at
``sim.tracking_bandwidth``; the object's planar joint is held where it stands), so the base
tracks the commanded (v, omega) within |v|, |omega|, ``base.accel_max`` and
``base.alpha_max``, and the arm the commanded joint velocities within
``arm.velocity_max`` and ``arm.acceleration_max`` (the reference, :class:`MotionReference`).
"""

import dataclasses as dc

import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import Context, Diagram, DiagramBuilder, EventStatus

from drake_mm.config import Scenario
from drake_mm.grasp_motion import GraspMotion, GraspMotionPlanner
from drake_mm.ik_set import IkSetSolver
from drake_mm.noise import PoseNoiseModel
from drake_mm.scenes import Scene
from drake_mm.sim.systems import (
    DONE,
    MODE,
    ActionDecider,
    ActionStep,
    ContactMonitor,
    ControlStep,
    Decider,
    MotionReference,
    PoseSensor,
    TrackingLaw,
)
from drake_mm.station import Station, make_station


@dc.dataclass
class Simulation:
    """What :func:`build_simulation` built.

    Attributes:
        station: The simulated station (``station.diagram`` is the whole simulation Diagram).
        diagram: The Diagram (ports ``command`` out, ``estimate`` out, ``plant_state`` out).
        simulator: Its Simulator (a monitor ends an episode at the first collision or when
            the robot is done).
        reference, sensor, monitor, controller: The systems inside (see the module docstring).
        visualizer: The MeshcatVisualizer, when a Meshcat was given.
    """

    station: Station
    diagram: Diagram
    simulator: Simulator
    reference: MotionReference
    sensor: PoseSensor
    monitor: ContactMonitor
    controller: ControlStep
    visualizer: MeshcatVisualizer | None = None

    @property
    def visualizer_meshcat(self) -> Meshcat:
        """The Meshcat the simulation draws in (``station.meshcat``)."""
        if self.station.meshcat is None:
            raise ValueError("the simulation was built without a Meshcat")
        return self.station.meshcat

    @property
    def context(self) -> Context:
        return self.simulator.get_mutable_context()

    def sub_context(self, system) -> Context:
        """The (mutable) context of one of the diagram's systems."""
        return system.GetMyMutableContextFromRoot(self.context)


def build_simulation(
    scenario: Scenario,
    decider: Decider | ActionDecider,
    *,
    noise_scale: float = 1.0,
    meshcat: Meshcat | None = None,
    action_port: bool = False,
) -> Simulation:
    """Builds the simulation Diagram with ``decider`` as the controller (swap the method by
    passing another decider; see :mod:`drake_mm.sim.controllers`).

    Args:
        scenario: The scenario (models, limits, ``control.dt``, ``sim`` block, noise).
        decider: The method's decision rule, run every control step (``control.dt``).
        noise_scale: Multiplies the scenario's pose noise (0 = ground truth).
        meshcat: If given, a MeshcatVisualizer draws the plant (illustration geometry).
        action_port: The decider is an :class:`~drake_mm.sim.systems.ActionDecider`: the
            controller is an :class:`~drake_mm.sim.systems.ActionStep` and the Diagram
            exports its ``action`` input and ``observation`` output (a gym environment's).

    Returns:
        The :class:`Simulation`; start an episode with :func:`reset_episode`.
    """
    builder = DiagramBuilder()
    station = make_station(
        scenario, meshcat, builder=builder, time_step=scenario.sim.time_step, prefix="sim"
    )
    plant, h = station.plant, scenario.sim.time_step
    twin = make_station(scenario)  # the grasp motion is planned on a kinematic twin
    solver = IkSetSolver(twin)
    planner = GraspMotionPlanner(twin, solver)

    def grasp_motion(base_pose, object_pose, q_arm) -> tuple[int, GraspMotion]:
        ik_set = solver.compute(base_pose, object_pose, reasons=False)
        return ik_set.count, planner.plan(base_pose, object_pose, q_arm, ik_set)

    reference = builder.AddNamedSystem("reference", MotionReference(station, grasp_motion))
    noise = PoseNoiseModel.from_config(scenario.noise, noise_scale)
    sensor = builder.AddNamedSystem("sensor", PoseSensor(station, noise, scenario.control.dt))
    period = scenario.sim.contact_period or h
    monitor = builder.AddNamedSystem("monitor", ContactMonitor(station, period))
    step = ActionStep if action_port else ControlStep
    controller = builder.AddNamedSystem(
        "controller",
        step(decider, station, scenario.control.dt),  # type: ignore[arg-type]
    )
    law = builder.AddNamedSystem(
        "tracking_law", TrackingLaw(station, scenario.sim.tracking_bandwidth)
    )
    dynamics = builder.AddNamedSystem("inverse_dynamics", InverseDynamics(plant))
    state = plant.get_state_output_port()
    builder.Connect(state, law.GetInputPort("state"))
    builder.Connect(reference.GetOutputPort("desired_state"), law.GetInputPort("desired_state"))
    builder.Connect(
        reference.GetOutputPort("desired_acceleration"), law.GetInputPort("desired_acceleration")
    )
    builder.Connect(state, dynamics.get_input_port_estimated_state())
    builder.Connect(
        law.GetOutputPort("acceleration"), dynamics.get_input_port_desired_acceleration()
    )
    builder.Connect(
        dynamics.get_output_port_generalized_force(),
        plant.get_applied_generalized_force_input_port(),
    )
    for system in (reference, sensor, controller):
        builder.Connect(state, system.GetInputPort("state"))
    builder.Connect(sensor.GetOutputPort("estimate"), controller.GetInputPort("estimate"))
    builder.Connect(controller.GetOutputPort("command"), reference.GetInputPort("command"))
    builder.Connect(station.scene_graph.get_query_output_port(), monitor.GetInputPort("query"))
    builder.ExportOutput(controller.GetOutputPort("command"), "command")
    builder.ExportOutput(sensor.GetOutputPort("estimate"), "estimate")
    builder.ExportOutput(state, "plant_state")
    if action_port:
        builder.ExportInput(controller.GetInputPort("action"), "action")
        builder.ExportOutput(controller.GetOutputPort("observation"), "observation")
    visualizer = station.visualizer  # make_station drew the plant in ``meshcat``
    diagram = builder.Build()
    station.diagram = diagram
    simulator = Simulator(diagram)
    sim = Simulation(
        station, diagram, simulator, reference, sensor, monitor, controller, visualizer
    )

    def monitor_episode(context: Context) -> EventStatus:
        mode = reference.GetMyContextFromRoot(context).get_discrete_state(0).get_value()[MODE]
        if mode == DONE or monitor.collision_time(monitor.GetMyContextFromRoot(context)):
            return EventStatus.ReachedTermination(diagram, "episode over")
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor_episode)
    return sim


def reset_episode(
    sim: Simulation,
    scene: Scene,
    *,
    q_arm=None,
    rng: np.random.Generator | None = None,
) -> None:
    """Puts the simulation at a scene's initial condition, at rest, at time 0: the robot at
    the start pose with the arm tucked (or ``q_arm``), the object at its pose, the sensor
    drawing from the scene's generator (or ``rng``), the controller's memory fresh.

    Raises:
        ValueError: non-finite values or an object off the table (the stepped scene's checks).
    """
    st = sim.station
    q_arm = np.asarray(st.scenario.arm.tucked if q_arm is None else q_arm, float)
    base, obj = np.asarray(scene.base_pose, float), np.asarray(scene.object_pose, float)
    for name, v, n in (("base_pose", base, 3), ("object_pose", obj, 3), ("q_arm", q_arm, 6)):
        if v.shape != (n,) or not np.all(np.isfinite(v)):
            raise ValueError(f"{name} must be {n} finite numbers, got {v.tolist()}")
    if np.hypot(obj[0], obj[1]) + 0.05 / np.sqrt(2) > st.table_radius:
        raise ValueError(f"object off the table: ({obj[0]:.3f}, {obj[1]:.3f})")
    context = sim.context
    sim.diagram.SetDefaultContext(context)
    context.SetTime(0.0)
    plant_context = sim.sub_context(st.plant)
    st.plant.SetPositions(plant_context, st.full_q(base, q_arm, obj))
    st.plant.SetVelocities(plant_context, np.zeros(st.plant.num_velocities()))
    sim.sub_context(sim.reference).SetDiscreteState(sim.reference.initial_state(base, q_arm, obj))
    sim.sensor.set_generator(sim.sub_context(sim.sensor), scene.rng() if rng is None else rng)
    sim.controller.reset(sim.sub_context(sim.controller))
    sim.simulator.Initialize()
