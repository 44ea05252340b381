"""Closed-loop simulation of the mobile UR5e in Drake's Simulator, every method a controller.

* :mod:`drake_mm.sim.diagram`: :func:`build_simulation` (the Diagram) and :func:`reset_episode`;
* :mod:`drake_mm.sim.systems`: the LeafSystems (motion reference, pose sensor, contact monitor,
  control step);
* :mod:`drake_mm.sim.controllers`: the decider registry (methods as controllers);
* :mod:`drake_mm.sim.episode`: one episode as an evaluation row.
"""
