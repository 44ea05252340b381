"""Model-based planning: IRM, navigation and the PBP / MDI / MNI / MNMM baselines."""
