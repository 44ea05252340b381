"""The learned side: the layered environment of ``ours`` and its layers, the learning baselines
HRL and CL, training (:mod:`rl.learn`), acting with stored policies, and the paper's learning
results (report, Fig. 6, sweep)."""
