"""Watching a policy: scripted trajectories, USD/PNG recording, video, the browser viewer and plots."""
