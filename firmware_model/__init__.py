"""Cycle-level model of the positioning board: the MCU, the firmware on it, and the world it senses.

Subpackages keep the three apart so the firmware never reads ground truth:

- ``firmware_model.mcu``: clock, event kernel, NVIC and peripherals (firmware-agnostic);
- ``firmware_model.firmware``: the fixed-point positioning firmware that runs on the MCU model;
- ``firmware_model.world``: robot base, passive omni wheels, encoders and the fiber-optic gyro.
"""

# With OPWS_PURE_PYTHON=1 the subpackages' compiled modules are imported from their source.
import protocol._native  # noqa: F401
