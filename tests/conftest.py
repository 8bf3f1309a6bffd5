"""Shared by every unit test: ``tests/support`` (helpers such as :mod:`fuzzing`) on the path.

Only that folder goes on ``sys.path``: ``tests/`` itself would let ``tests/protocol`` and
``tests/host`` shadow the real packages.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent / "support"))
