"""airship_fc: flight controller for stratospheric airships.

Layers (docs/architecture.md; tests/test_architecture.py holds the import rules):
- ``core``: the mathematics (model, kinematics, reference, bounds, observers, laws,
  controller). Pure numpy; imports no I/O library.
- ``sim``: the simulated truth (plant, disturbances); ``params`` / ``scenario``: TOML files ->
  validated frozen dataclasses; ``simulation``: plant + controller in one process.
- ``mavlink``, ``telemetry``: the adapters (MAVLink, Zenoh); ``runtime``: loop clock and process
  utilities; ``service``: the control service; ``analysis``: metrics, figures, logs.
- ``cli``: the ``airship-fc`` command. The SITL vehicle (``sitl``) and the tools (``tools``) sit
  on top and are imported by nothing here.
"""

__version__ = "0.1.0"
