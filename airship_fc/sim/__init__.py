"""The simulated airship's truth: the core's model integrated with RK4 (``plant``) under the
disturbances of a scenario (``disturbance``). Used by the in-process simulation and by the
SITL vehicle alike; it imports the core and nothing that does I/O."""
