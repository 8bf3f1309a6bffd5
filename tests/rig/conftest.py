"""Helpers of the rig tests (this folder is put on ``sys.path`` for ``rig_helpers``)."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
