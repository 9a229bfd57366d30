"""The SITL airship: the simulated truth (``airship_fc.sim``) as a MAVLink vehicle on UDP.

``sitl`` uses ``airship_fc`` (the model, the truth plant, the MAVLink adapter, the loop
clock) and is imported by nothing in ``airship_fc``; it never uses the control service.
"""
