"""What a finished trajectory says: metrics, the paper's theory (conditions, bounds), figures.
Reads a Trajectory; never steps the physics."""
