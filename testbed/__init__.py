"""The testbed application: the ``testbed`` command, the demo and experiment orchestration.

It only wires :mod:`sim`, :mod:`learning` and :mod:`estimation` together; nothing imports it.
"""

import os

__version__ = "0.1.0"

# rerun's Rust side logs to stderr by itself (ANSI-coloured WARN and ERROR lines: a cut file, a
# failed write); the command reports each such case in its own one line instead. Set before rerun
# is imported, and inherited by the sweep's workers; a RUST_LOG the user sets wins.
os.environ.setdefault("RUST_LOG", "off")
