"""The paper's reproduction: the one-command report, Fig. 5 sweeps, Fig. 6, their plots."""
