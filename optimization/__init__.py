"""Model-based planning: IRM, navigation, the PBP/MDI/MNI/MNMM baselines (see the planning issue)."""
