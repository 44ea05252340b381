"""Ray, for work that outgrows one machine: a local cluster by default, an existing one with
an address. Used by ``drake-mm evaluate --engine ray`` and ``drake-mm sweep``."""

from __future__ import annotations

import os

from drake_mm.errors import DrakeMmError

ENGINES = ("local", "ray")


class RayError(DrakeMmError):
    """Ray is missing or its cluster cannot be reached."""


def check_engine(engine: str) -> str:
    if engine not in ENGINES:
        raise ValueError(f"--engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    return engine


def start_ray(address: str | None = None, num_cpus: int | None = None):
    """``ray.init``: joins the cluster at ``address`` (``auto``, ``HOST:PORT`` or
    ``ray://HOST:PORT``), or starts a local one on this machine with ``num_cpus`` CPUs
    (default: all). Already initialised: reused. Returns the ``ray`` module.

    Raises:
        RayError: Ray is not installed, or the address cannot be reached.
    """
    try:
        import ray
    except ImportError:
        raise RayError("Ray is not installed (pip install 'ray>=2.9')") from None
    if ray.is_initialized():
        return ray
    # (Workers set one torch thread each themselves: a runtime_env would cost a setup agent.)
    kwargs: dict = {"include_dashboard": False, "log_to_driver": False}
    if address:
        kwargs["address"] = address
    elif num_cpus is not None:
        kwargs["num_cpus"] = int(num_cpus)
    os.environ.setdefault("RAY_DEDUP_LOGS", "0")
    try:
        ray.init(**kwargs)
    except (ConnectionError, RuntimeError, ValueError) as e:
        where = f"the Ray cluster at {address}" if address else "a local Ray cluster"
        msg = " ".join(str(e).split())[:200]
        raise RayError(f"could not start or join {where}: {msg}") from None
    return ray


__all__ = ["ENGINES", "RayError", "check_engine", "start_ray"]
