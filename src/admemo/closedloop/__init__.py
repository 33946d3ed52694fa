"""Closed-loop evaluation in the embedded all-way-stop world (issue 12): episodes, metrics, the eval command."""
