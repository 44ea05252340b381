"""Methods as controllers of the simulation: the decider registry and an open-loop decider.

A method runs in the simulator through a :class:`~drake_mm.sim.systems.Decider` (its decision
rule; :class:`~drake_mm.sim.systems.ControlStep` makes it a LeafSystem). The upper packages
register a :class:`ControllerSpec` per method name through entry points (group
``drake_mm.controllers`` in ``pyproject.toml``): the learned policies in ``rl/sim_control.py``,
the planners with their executor in ``optimization/sim_control.py``. The foundation names no
method; :func:`get_controller` looks the name up.
"""

import dataclasses as dc
from collections.abc import Callable, Sequence
from importlib.metadata import entry_points

import numpy as np

from drake_mm.execution import Command
from drake_mm.methods import MethodContext, UnknownMethodError
from drake_mm.sim.systems import Decider

CONTROLLER_GROUP = "drake_mm.controllers"


@dc.dataclass(frozen=True)
class ControllerSpec:
    """A method's controller: ``build(MethodContext) -> Decider`` (a module-level callable)."""

    name: str
    build: Callable[[MethodContext], Decider]


_CONTROLLERS: dict[str, ControllerSpec] = {}
_LOADED = False


def register_controller(spec: ControllerSpec) -> ControllerSpec:
    """Adds a controller (tests and scripts; installed ones come from entry points)."""
    _load()
    _CONTROLLERS[spec.name.strip().lower()] = spec
    return spec


def _load() -> None:
    global _LOADED
    if not _LOADED:
        _LOADED = True
        for ep in entry_points(group=CONTROLLER_GROUP):
            spec = ep.load()
            _CONTROLLERS.setdefault(spec.name.lower(), spec)


def controllers() -> dict[str, ControllerSpec]:
    """Every registered controller by method name (sorted)."""
    _load()
    return dict(sorted(_CONTROLLERS.items()))


def get_controller(name: str) -> ControllerSpec:
    """The controller of method ``name``.

    Raises:
        UnknownMethodError: no controller is registered for it (the message lists those that
            are).
    """
    specs = controllers()
    key = name.strip().lower()
    if key not in specs:
        raise UnknownMethodError(
            f"method {name!r} has no simulator controller; those with one: "
            f"{', '.join(specs) or 'none'}"
        )
    return specs[key]


@dc.dataclass(frozen=True)
class OpenLoop:
    """A :class:`~drake_mm.sim.systems.Decider` that plays fixed commands, one per control
    step, then stops (or grasps, with ``grasp_at_end``): the open-loop tests' controller.

    Attributes:
        commands: Per step (v, omega, qdot_1..6), shape (N, 8).
        grasp_at_end: Grasp after the last command instead of stopping.
    """

    commands: np.ndarray
    grasp_at_end: bool = False

    @classmethod
    def of(cls, commands: Sequence[Sequence[float]], grasp_at_end: bool = False) -> "OpenLoop":
        c = np.asarray(commands, dtype=float).reshape(-1, 8)
        if not np.all(np.isfinite(c)):
            raise ValueError(f"commands must be finite, got {c.tolist()}")
        return cls(c, grasp_at_end)

    def initial_memory(self) -> int:
        return 0

    def decide(self, memory: int, estimate_B, base_pose, q_arm) -> tuple[int, Command | None]:
        if memory >= len(self.commands):
            grasp = Command(0.0, 0.0, np.zeros(6), True)
            return memory, grasp if self.grasp_at_end else None
        c = self.commands[memory]
        return memory + 1, Command(float(c[0]), float(c[1]), c[2:].copy(), False)

    def outcome(self, memory: int) -> dict:
        return {"failure": "" if self.grasp_at_end else "open loop: commands played"}


__all__ = [
    "CONTROLLER_GROUP",
    "ControllerSpec",
    "OpenLoop",
    "controllers",
    "get_controller",
    "register_controller",
]
