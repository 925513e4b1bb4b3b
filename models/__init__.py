"""MJCF worlds and maze layouts shipped with the testbed: data only, installed as ``sim.models``
and found with ``sim.layouts.models_dir()``."""
