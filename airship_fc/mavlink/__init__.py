"""MAVLink adapter: the airship dialect and its enums, UDP endpoints on the asyncio loop,
state decoding, message encoding, tlogs, signing.

The math core never sees a MAVLink message: this package translates at the boundary. It is
the only place that imports pymavlink or writes a protocol number.
"""

import os

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink is imported anywhere below
