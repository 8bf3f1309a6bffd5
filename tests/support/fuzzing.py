"""How deep the byte-stream fuzz tests go: CI depth by default, deeper on request.

The property tests of the three stream decoders (the protocol decoder, the firmware's command
parser and its gyro frame receiver) take their settings from :func:`fuzz`. Set
``OPWS_FUZZ_SCALE=N`` to run N times their CI example count, for a long fuzz outside CI::

    OPWS_FUZZ_SCALE=100 pytest tests/protocol/test_protocol_decoder.py \
        tests/firmware/test_fw_device_parser.py tests/firmware/test_fw_gyro.py
"""

from __future__ import annotations

import os

from hypothesis import settings

_RAW_SCALE = os.environ.get("OPWS_FUZZ_SCALE", "1")
if not _RAW_SCALE.isdigit() or int(_RAW_SCALE) < 1:
    raise ValueError(f"OPWS_FUZZ_SCALE: expected a whole number >= 1, got {_RAW_SCALE!r}")
#: Multiplier of every fuzz test's example count.
SCALE = int(_RAW_SCALE)


def fuzz(examples: int) -> settings:
    """Hypothesis settings for a fuzz test: ``examples`` × :data:`SCALE` examples, no deadline."""
    return settings(max_examples=examples * SCALE, deadline=None)
