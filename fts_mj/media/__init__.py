"""Pictures of a run: the off-screen GL backend, the renderer, text overlays and the video
writer. Replays what the Trajectory logged (states, deliveries, graph); rebuilds nothing."""
