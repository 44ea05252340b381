"""Ray, for work that outgrows one machine: a local cluster by default, an existing one with
an address. Used by ``drake-mm evaluate --engine ray`` and ``drake-mm sweep``; and the one
rule every ``--workers`` goes through (:func:`cap_workers`).

A local cluster that drake-mm starts is Ray's token-authenticated one (Ray >= 2.59 turns
token authentication on by default for local clusters; the token is ``~/.ray/auth_token``),
and it listens on 127.0.0.1 only. ``RAY_AUTH_MODE=disabled`` in the environment would start
it without authentication: drake-mm refuses that unless asked
(``--allow-unauthenticated-ray`` or ``DRAKE_MM_ALLOW_UNAUTHENTICATED_RAY=1``).
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from typing import Any, TextIO

from drake_mm.errors import DrakeMmError
from drake_mm.extras import install_hint

ENGINES = ("local", "ray")
#: The first Ray release that turns token authentication on by default for local clusters.
RAY_TOKEN_AUTH_DEFAULT = (2, 59)
RAY_REQUIREMENT = "ray>=2.59,<3"
#: Set to 1 to start a local cluster without token authentication (``RAY_AUTH_MODE=disabled``).
ALLOW_UNAUTHENTICATED_ENV = "DRAKE_MM_ALLOW_UNAUTHENTICATED_RAY"
ALLOW_UNAUTHENTICATED_FLAG = "--allow-unauthenticated-ray"
# Ray's own switch for a cluster of one machine (its default on macOS and Windows): the node's
# address is the loopback address, on which Ray's servers then listen alone.
_RAY_CLUSTERS_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


class RayError(DrakeMmError):
    """Ray is missing, its cluster cannot be reached, or it would start unauthenticated."""


def check_engine(engine: str) -> str:
    if engine not in ENGINES:
        raise ValueError(f"--engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    return engine


def usable_cpus() -> int:
    """The cores this process may run on (its affinity mask; the machine's count where the
    platform has no affinity)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def cap_workers(
    requested: int,
    *,
    items: int | None = None,
    cpus: int | None = None,
    cpus_are: str = "usable CPUs",
    what: str = "--workers",
    note: TextIO | None = None,
    quiet: bool = False,
) -> int:
    """The number of workers to start: ``min(requested, items, cpus)``, at least 1. When that
    is fewer than ``requested``, one line on ``note`` (default stderr) says so and why.

    Args:
        requested: What the user asked for (``--workers``).
        items: Work items that can run at once (episodes, chunks, trials); None: no limit.
        cpus: CPUs the workers can run on; None: :func:`usable_cpus`.
        cpus_are: What ``cpus`` counts, for the note (``usable CPUs``, ``CPUs of the Ray
            cluster``).
        what: The flag or key the count came from, for the note.
        note: Where the note goes.
        quiet: No note (a default value capped, not the user's request).
    """
    cpus = max(1, usable_cpus() if cpus is None else cpus)
    limits = {f"{cpus} {cpus_are if cpus > 1 else cpus_are.replace('CPUs', 'CPU')}": cpus}
    if items is not None:
        items = max(1, items)
        limits[f"{items} work item{'s' if items > 1 else ''}"] = items
    n = max(1, min(requested, *limits.values()))
    if n < requested and not quiet:
        why = " and ".join(k for k, v in limits.items() if v == n)
        print(f"drake-mm: {what} {requested} capped to {n} ({why})", file=note or sys.stderr)
    return n


def _version(text: str) -> tuple[int, ...]:
    parts = []
    for p in text.split(".")[:2]:
        digits = "".join(c for c in p if c.isdigit())
        parts.append(int(digits) if digits else 0)
    return tuple(parts)


def unauthenticated_allowed(allow: bool = False) -> bool:
    """Whether the user asked for a local cluster without token authentication (the flag, or
    ``DRAKE_MM_ALLOW_UNAUTHENTICATED_RAY=1``)."""
    return allow or os.environ.get(ALLOW_UNAUTHENTICATED_ENV, "").strip().lower() in (
        "1",
        "true",
        "yes",
    )


def check_local_auth(allow_unauthenticated: bool = False, ray_version: str | None = None) -> None:
    """Refuses to start a local cluster that would run without token authentication: with
    ``RAY_AUTH_MODE`` set to anything but ``token``, or a Ray older than the first release
    with token authentication on by default.

    Raises:
        RayError: One line naming the problem and the way out.
    """
    if unauthenticated_allowed(allow_unauthenticated):
        return
    mode = os.environ.get("RAY_AUTH_MODE")
    if mode is not None and mode.strip().lower() != "token":
        raise RayError(
            f"RAY_AUTH_MODE={mode} would start a local Ray cluster without token "
            "authentication (it runs code for whoever reaches its ports); unset RAY_AUTH_MODE, "
            f"or pass {ALLOW_UNAUTHENTICATED_FLAG} (or {ALLOW_UNAUTHENTICATED_ENV}=1) to start "
            "it anyway"
        )
    if ray_version is not None and _version(ray_version) < RAY_TOKEN_AUTH_DEFAULT:
        raise RayError(
            f"Ray {ray_version} starts local clusters without token authentication; "
            f"pip install '{RAY_REQUIREMENT}', or pass {ALLOW_UNAUTHENTICATED_FLAG}"
        )


@contextlib.contextmanager
def _loopback_node() -> Iterator[None]:
    """While a local cluster starts: its node's address is 127.0.0.1, so that the GCS, the
    raylet, the workers and the driver listen on the loopback interface only (Ray's own
    single-machine mode; its processes inherit the environment). Restored afterwards, so that
    a later ``ray.init(address=...)`` of this process is not bound to loopback."""
    before = os.environ.get(_RAY_CLUSTERS_ENV)
    os.environ[_RAY_CLUSTERS_ENV] = "0"
    ray_constants: Any = None
    try:  # read at Ray's import: set it too where Ray was imported before
        from ray._private import ray_constants
    except ImportError:  # pragma: no cover (another Ray layout: the environment alone)
        pass
    flag = getattr(ray_constants, "ENABLE_RAY_CLUSTER", None)
    if flag is not None:
        ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        yield
    finally:
        if flag is not None:
            ray_constants.ENABLE_RAY_CLUSTER = flag
        if before is None:
            os.environ.pop(_RAY_CLUSTERS_ENV, None)
        else:
            os.environ[_RAY_CLUSTERS_ENV] = before


def _token_auth_on() -> bool | None:
    """Whether this process's Ray runs with token authentication (None: this Ray cannot
    say)."""
    try:
        from ray._private.authentication.authentication_utils import is_token_auth_enabled
    except ImportError:
        return None
    return bool(is_token_auth_enabled())


def start_ray(
    address: str | None = None,
    num_cpus: int | None = None,
    *,
    allow_unauthenticated: bool = False,
):
    """``ray.init``: joins the cluster at ``address`` (``auto``, ``HOST:PORT`` or
    ``ray://HOST:PORT``), or starts a local one on this machine with ``num_cpus`` CPUs
    (default: :func:`usable_cpus`) — always a new one: a running ``ray start`` cluster or
    ``RAY_ADDRESS`` is joined only with ``address``. A local cluster runs with token
    authentication and listens on 127.0.0.1. Already initialised: reused. Returns the ``ray``
    module.

    Raises:
        RayError: Ray is not installed, the address cannot be reached, or a local cluster
            would start without token authentication (see :func:`check_local_auth`).
    """
    local = not address
    if local:
        check_local_auth(allow_unauthenticated)  # before Ray is imported: nothing started
    try:
        import ray
    except ImportError:
        raise RayError(f"Ray is not installed: {install_hint('ray')}") from None
    if ray.is_initialized():
        return ray
    # (Workers set one torch thread each themselves: a runtime_env would cost a setup agent.)
    kwargs: dict = {"include_dashboard": False, "log_to_driver": False}
    if local:
        check_local_auth(allow_unauthenticated, ray.__version__)
        kwargs["address"] = "local"
        kwargs["num_cpus"] = int(num_cpus) if num_cpus is not None else usable_cpus()
    else:
        kwargs["address"] = address
    os.environ.setdefault("RAY_DEDUP_LOGS", "0")
    try:
        with _loopback_node() if local else contextlib.nullcontext():
            ray.init(**kwargs)
    except (ConnectionError, RuntimeError, ValueError) as e:
        where = f"the Ray cluster at {address}" if address else "a local Ray cluster"
        msg = " ".join(str(e).split())[:200]
        raise RayError(f"could not start or join {where}: {msg}") from None
    if local:
        if _token_auth_on() is False and not unauthenticated_allowed(allow_unauthenticated):
            ray.shutdown()
            raise RayError(
                "the local Ray cluster started without token authentication; unset "
                f"RAY_AUTH_MODE, or pass {ALLOW_UNAUTHENTICATED_FLAG}"
            )
        gcs = str(ray.get_runtime_context().gcs_address)
        if not gcs.startswith(("127.", "[::1]", "localhost")):
            print(
                f"drake-mm: this Ray listens on {gcs} (not loopback only): its ports are "
                "protected by the token alone",
                file=sys.stderr,
            )
    return ray


def cluster_cpus(ray) -> int:
    """The CPUs of the Ray cluster this process is connected to (at least 1)."""
    return max(1, int(ray.cluster_resources().get("CPU", 0)))


def die_with_parent(parent: int) -> None:
    """In a pool worker: end this process as soon as ``parent`` (the pid of the process that
    started the pool) is gone, also when it was killed with SIGKILL and could not stop its
    pool. A worker otherwise stays blocked on its task queue for ever (other workers hold the
    queue's write end), and keeps multiprocessing's resource tracker alive with it.

    Linux: the kernel sends SIGKILL when the thread that started the worker ends
    (``prctl(PR_SET_PDEATHSIG)``; pools are started from the training's main thread).
    Elsewhere: a daemon thread polls the parent's pid every half second.
    """
    import signal
    import sys
    import threading
    import time

    if sys.platform.startswith("linux"):
        import ctypes

        try:
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) == 0  # 1: PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            armed = False
    else:
        armed = False
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)
    if not armed:

        def watch() -> None:
            while os.getppid() == parent:
                time.sleep(0.5)
            os._exit(1)

        threading.Thread(target=watch, name="die-with-parent", daemon=True).start()


__all__ = [
    "ALLOW_UNAUTHENTICATED_ENV",
    "ALLOW_UNAUTHENTICATED_FLAG",
    "ENGINES",
    "RAY_REQUIREMENT",
    "RAY_TOKEN_AUTH_DEFAULT",
    "RayError",
    "cap_workers",
    "check_engine",
    "check_local_auth",
    "cluster_cpus",
    "die_with_parent",
    "start_ray",
    "unauthenticated_allowed",
    "usable_cpus",
]
