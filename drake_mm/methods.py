"""Methods of the evaluation as one registry: a method runs an episode on a scene and returns
the episode row the harness writes.

The foundation knows no method. The upper packages register theirs — the planners of
``optimization/``, the learned policies of ``rl/`` — through Python entry points in
``pyproject.toml`` (group ``drake_mm.methods``, each naming a :class:`MethodSpec`), the
convention Gymnasium and pytest plugins use; a script or test may also call
:func:`register_method`. The per-scene lower bound is registered the same way (group
``drake_mm.bounds``). The harness (:mod:`drake_mm.evaluation`) and the CLI only look names up.

Episode rows have the columns of :data:`ROW_FIELDS` (times in s; ``nav_time``, ``manip_time``,
``total_time`` are NaN-free for successful episodes; ``grasp_by`` says who decided the grasp:
a learned ``policy``, an execution ``rule`` that fired it, a ``planner``; optional, see
:data:`ROW_DEFAULTS`).
"""

import dataclasses as dc
from collections.abc import Callable
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

from drake_mm.config import Scenario
from drake_mm.errors import DrakeMmError
from drake_mm.scenes import Scene

if TYPE_CHECKING:  # recordings import the methods' traces only when they record
    import numpy as np

    from drake_mm.viz.recording import EpisodeTrace

METHOD_GROUP = "drake_mm.methods"
BOUND_GROUP = "drake_mm.bounds"

ROW_FIELDS = (
    "method",
    "scene",
    "success",
    "failure",
    "nav_time",
    "manip_time",
    "total_time",
    "replans",
    "steps",
    "plan_compute_s",
    "ik_true",
    "final_x",
    "final_y",
    "final_theta",
    "grasp_by",
)
#: Row fields a method may leave out, with the value the harness writes then.
ROW_DEFAULTS = {"grasp_by": ""}
#: Values of ``grasp_by``: who decided the episode's grasp ('' when there was none).
GRASP_BY = ("policy", "rule", "planner", "")


class Method(Protocol):
    """One method, built for one process: ``run`` plays one episode."""

    def run(self, scene: Scene) -> dict:
        """The episode row (keys :data:`ROW_FIELDS`) of this method on ``scene``."""
        ...


@runtime_checkable
class Recordable(Protocol):
    """A method whose episode can be recorded (``show-policy``, ``show-plan``,
    ``compare-episode``)."""

    def trace(self, scene: Scene, seed: int | None = None) -> "EpisodeTrace":
        """The episode on ``scene`` as a trace (its row is the one ``run`` returns)."""
        ...


@runtime_checkable
class ShowsIrm(Protocol):
    """A method that plans on the inverse reachability map and can show its slice."""

    def irm_slice(self, object_pose) -> "tuple[np.ndarray, np.ndarray]":
        """The map's base positions and |IK| for an object pose (what the recordings draw)."""
        ...


@dc.dataclass(kw_only=True)
class MethodContext:
    """What a method is built from.

    Attributes:
        scenario: The scenario every method of the evaluation shares.
        noise_scale: Multiplies the scenario's pose noise (0 = ground truth).
        replan: Whether planners re-check and re-plan on arrival.
        policy: Policy folder given for this method (``--policy NAME=DIR``), or None.
        cache: Objects shared by the methods built in one process (e.g. one station and IRM
            for all planners); use :meth:`shared`.
        trust_pickle: Also load policy files that go through pickle (SB3 ``.zip``; they can
            run code when loaded) — only for folders the user made (``--trust-pickle``).
    """

    scenario: Scenario
    noise_scale: float = 1.0
    replan: bool = True
    policy: str | None = None
    cache: dict = dc.field(default_factory=dict)
    trust_pickle: bool = False

    def shared(self, key: str, make: Callable[[], Any]) -> Any:
        """``cache[key]``, made by ``make()`` the first time."""
        if key not in self.cache:
            self.cache[key] = make()
        return self.cache[key]


@dc.dataclass(frozen=True)
class MethodSpec:
    """A registered method.

    Attributes:
        name: Registry name (lower case), as given to ``--methods``.
        summary: One line shown by ``drake-mm evaluate --list-methods``.
        build: ``MethodContext -> Method`` (a module-level callable: worker processes import it).
        check: Optional ``MethodContext -> None`` run once before any episode, raising a clear
            error (e.g. a missing policy) so that a run fails before it starts.
        takes_policy: Whether ``--policy NAME=DIR`` applies to this method.
        bare_policy: Whether a bare ``--policy DIR`` (no ``NAME=``) is this method's (one
            registered method at most, ``ours``).
        rank: Position in listings and in the default method list (then by name).
    """

    name: str
    summary: str
    build: Callable[[MethodContext], Method]
    check: Callable[[MethodContext], None] | None = None
    takes_policy: bool = False
    bare_policy: bool = False
    rank: int = 100


@dc.dataclass(frozen=True)
class BoundSpec:
    """A registered per-scene lower bound: ``build(scenario)`` returns a callable
    ``Scene -> {"bound_nav_time", "bound_manip_time", "bound_total_time"}``."""

    name: str
    summary: str
    build: Callable[[Scenario], Callable[[Scene], dict]]


class UnknownMethodError(ValueError):
    """A method name that is not registered (the message lists the registered ones)."""


_METHODS: dict[str, MethodSpec] = {}
_BOUNDS: dict[str, BoundSpec] = {}
_LOADED = False


def register_method(spec: MethodSpec, *, replace: bool = False) -> MethodSpec:
    """Adds a method to the registry (``replace`` to overwrite one of the same name)."""
    _load_entry_points()
    if not isinstance(spec, MethodSpec):
        raise TypeError(f"register_method needs a MethodSpec, got {type(spec).__name__}")
    name = spec.name.strip().lower()
    if not name or "," in name or "=" in name:
        raise ValueError(f"invalid method name {spec.name!r}")
    if name in _METHODS and not replace and _METHODS[name] is not spec:
        raise ValueError(f"method {name!r} is already registered")
    _METHODS[name] = dc.replace(spec, name=name)
    return _METHODS[name]


def unregister_method(name: str) -> None:
    """Removes a method (tests use it to clean up)."""
    _METHODS.pop(name.strip().lower(), None)


def register_bound(spec: BoundSpec) -> BoundSpec:
    _load_entry_points()
    _BOUNDS[spec.name] = spec
    return spec


def _load_entry_points() -> None:
    global _LOADED
    if _LOADED:
        return
    _LOADED = True
    for ep in entry_points(group=METHOD_GROUP):
        spec = ep.load()
        _METHODS.setdefault(spec.name.lower(), spec)
    for ep in entry_points(group=BOUND_GROUP):
        spec = ep.load()
        _BOUNDS.setdefault(spec.name, spec)


def registered_methods() -> dict[str, MethodSpec]:
    """Every registered method by name, ordered by (rank, name)."""
    _load_entry_points()
    return dict(sorted(_METHODS.items(), key=lambda kv: (kv[1].rank, kv[0])))


def get_method(name: str) -> MethodSpec:
    """The spec registered as ``name``.

    Raises:
        UnknownMethodError: unknown name; the message lists the registered ones.
    """
    methods = registered_methods()
    key = name.strip().lower()
    if key not in methods:
        raise UnknownMethodError(
            f"unknown method {name!r}; registered: {', '.join(methods) or 'none'}"
        )
    return methods[key]


def bare_policy_method() -> str | None:
    """The method a bare ``--policy DIR`` belongs to (its spec says ``bare_policy``), or None.

    Raises:
        ValueError: more than one registered method claims it.
    """
    owners = [n for n, s in registered_methods().items() if s.bare_policy]
    if len(owners) > 1:
        raise ValueError(f"several methods claim a bare --policy: {', '.join(owners)}")
    return owners[0] if owners else None


def available_methods(
    scenario: Scenario, noise_scale: float = 1.0
) -> tuple[list[str], dict[str, str]]:
    """The registered methods whose check passes here (a learned one needs its policy), in
    listing order, and for each other one the one-line reason its check gave."""
    ok, skipped = [], {}
    for name, spec in registered_methods().items():
        try:
            if spec.check is not None:
                spec.check(MethodContext(scenario=scenario, noise_scale=noise_scale))
            ok.append(name)
        except DrakeMmError as e:  # a method that cannot run here is left out, saying why
            skipped[name] = " ".join(str(e).split())
    return ok, skipped


def get_bound() -> BoundSpec | None:
    """The registered lower bound (the first one), or None when none is installed."""
    _load_entry_points()
    return next(iter(_BOUNDS.values()), None)
