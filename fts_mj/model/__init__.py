"""The robots: scene composition (dm_control.mjcf), the MuJoCo and analytic plants, the
paper's printed model and the Pinocchio oracle. Reads the scenario; knows nothing of the
network or the control law."""
