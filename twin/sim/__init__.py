"""Time-domain simulation: the MJCF model, the compiled callback, the MuJoCo run."""
