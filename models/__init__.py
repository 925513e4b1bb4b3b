"""MJCF worlds and maze layouts shipped with the testbed (data only; found with importlib.resources)."""
