"""The testbed application: the ``testbed`` command, the demo and experiment orchestration.

It only wires :mod:`sim`, :mod:`learning` and :mod:`estimation` together; nothing imports it.
"""

__version__ = "0.1.0"
