"""Keep bench/ off the import path: bench/learning.py and bench/estimation.py share their names
with the packages they measure. Import this first in every benchmark."""

import sys
from pathlib import Path

_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
