"""The method: the 1-step GA, the target selectors and the reachable-peak planner, the preview
control law with its safety layer (numpy and compiled), and the one frame pipeline."""
