"""The control service (``airship-fc run``): reads the vehicle's state over MAVLink, runs
observer and law at a fixed rate (or in lockstep), sends wrench setpoints, publishes telemetry.

Modules, each one concept: ``config`` (the validated ``[service]`` options), ``cli`` (its
command-line flags), ``modes`` (the pure mode/failsafe state machine), ``periods`` (which
real-time period a moment belongs to; each served once), ``vehicle_link`` (the MAVLink side:
vehicle, states, commands, encoding), ``record`` (the flight record), ``service`` (the wiring
and the event loop).
"""
