"""``semoco-generator serve``: the 3D viewer with a prompt box (and, with a predictor, a "Continue" panel)."""
