"""The mission microservice (mavlink.io/en/services/mission.html): the transfers.

Upload (MISSION_COUNT, then MISSION_REQUEST_INT / MISSION_ITEM_INT item by item, MISSION_ACK),
download (MISSION_REQUEST_LIST, MISSION_COUNT, the ground station requesting each item),
MISSION_CLEAR_ALL, MISSION_SET_CURRENT, as the spec sequences them: items in order (an
out-of-order one is dropped and the expected one requested again, a repeated one ignored),
the request resent after 250 ms without an item, the upload cancelled after 5 resends; an item
that cannot be flown ends the upload with the MAV_MISSION_RESULT that names why, and the
mission in force stays as it was (nothing half-applied). The deprecated MISSION_ITEM and
MISSION_REQUEST are handled the same way (answered with MISSION_ITEM_INT). What an accepted
mission does to the flight is :mod:`airship_fc.service.mission_control`'s.
"""

from __future__ import annotations

import zlib
from typing import Callable

from airship_fc.mavlink.link import mavlink
from airship_fc.service.mission_items import MISSION, Item, Rejected, check_item, first_flown, item_of

#: the spec's timeouts and retries ("Timeouts and Retries")
ITEM_TIMEOUT_S = 0.25
MAX_RETRIES = 5
MAX_ITEMS = 500
MESSAGES = frozenset({"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
                      "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL",
                      "MISSION_SET_CURRENT"})


class MissionProtocol:
    """The vehicle's side of the mission microservice.

    ``send(msg)`` sends a message; ``home()`` returns the home position (or None); ``rules()``
    what a mission may ask (:class:`~airship_fc.service.mission_items.MissionRules`, in force now);
    ``accept(items)`` is called with a complete, checked upload and may raise
    :class:`Rejected` (e.g. the legs cannot be planned) — only then is the mission replaced;
    ``set_current(seq)`` is called for MISSION_SET_CURRENT / MAV_CMD_DO_SET_MISSION_CURRENT
    and returns an error text or None; ``accept([])`` when the mission is cleared
    (MISSION_CLEAR_ALL, or an upload of 0 items). Counters (``uploads``, ``rejected``, ``timeouts``,
    ``resent``, ``dropped``) are what a user sees in the summary.
    """

    def __init__(self, send: Callable, home: Callable, rules: Callable, accept: Callable, set_current: Callable,
                 say: Callable[[str], None], guided: Callable | None = None):
        self.send, self.home, self.rules = send, home, rules
        self.accept, self.on_set_current, self.say = accept, set_current, say
        #: ``guided(item) -> MAV_MISSION_RESULT``: an item with ``current = 2`` outside an upload,
        #: ArduPilot's "fly there now" (MAVProxy's ``guided LAT LON ALT``)
        self.on_guided = guided
        self.items: list[Item] = []
        self.opaque_id = 0
        self._upload: dict | None = None  # partner, count, items, deadline, retries
        self.uploads = self.rejected = self.timeouts = self.resent = self.dropped = self.downloads = 0

    # -- receiving -------------------------------------------------------------------------
    def handle(self, msg, now_s: float) -> None:
        name = msg.get_type()
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        mtype = getattr(msg, "mission_type", MISSION)
        if name in ("MISSION_SET_CURRENT",):
            self._set_current(int(msg.seq))
            return
        if mtype != MISSION:  # geofence, rally points: not kept by this vehicle
            if name != "MISSION_ACK":
                self._ack(partner, mavlink.MAV_MISSION_UNSUPPORTED, mtype)
            return
        if name == "MISSION_COUNT":
            self._start_upload(partner, int(msg.count), now_s)
        elif name in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._on_item(partner, msg, now_s)
        elif name == "MISSION_REQUEST_LIST":
            self.send(mavlink.MAVLink_mission_count_message(*partner, len(self.items), MISSION))
        elif name in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._send_item(partner, int(msg.seq))
        elif name == "MISSION_CLEAR_ALL":
            if self._upload is not None and self._upload["partner"] == partner:
                self._upload = None
            self._clear()
            self._ack(partner, mavlink.MAV_MISSION_ACCEPTED)
        elif name == "MISSION_ACK":  # the end of a download, or the partner cancelling its upload
            if self._upload is not None and self._upload["partner"] == partner:
                self._upload = None

    def tick(self, now_s: float) -> None:
        """Resend the outstanding item request when it timed out; cancel after MAX_RETRIES."""
        up = self._upload
        if up is None or now_s < up["deadline"]:
            return
        if up["retries"] >= MAX_RETRIES:
            self.timeouts += 1
            self._upload = None
            self._ack(up["partner"], mavlink.MAV_MISSION_OPERATION_CANCELLED)
            self.say(f"Mission upload timed out at item {len(up['items'])}")
            return
        up["retries"] += 1
        self.resent += 1
        self._request(now_s)

    # -- upload ----------------------------------------------------------------------------
    def _start_upload(self, partner, count: int, now_s: float) -> None:
        up = self._upload
        if up is not None and up["partner"] != partner:
            self._ack(partner, mavlink.MAV_MISSION_DENIED)  # busy with another ground station's
            return
        if count == 0:  # an empty mission is a clear
            self._upload = None
            self._clear()
            self._ack(partner, mavlink.MAV_MISSION_ACCEPTED)
            return
        if count > MAX_ITEMS:  # an error ends the transfer (the spec's "Errors"): none left in progress
            self._upload = None
            self._ack(partner, mavlink.MAV_MISSION_NO_SPACE)
            self.say(f"Mission of {count} items: at most {MAX_ITEMS}")
            return
        # a repeated MISSION_COUNT (our first request lost) restarts the same transfer
        self._upload = {"partner": partner, "count": count, "items": [], "deadline": 0.0, "retries": 0}
        self._request(now_s)

    def _request(self, now_s: float) -> None:
        up = self._upload
        up["deadline"] = now_s + ITEM_TIMEOUT_S
        self.send(mavlink.MAVLink_mission_request_int_message(*up["partner"], len(up["items"]), MISSION))

    def _on_item(self, partner, msg, now_s: float) -> None:
        up = self._upload
        if msg.current == 2 and (up is None or up["partner"] != partner) and self.on_guided is not None:
            try:
                self._ack(partner, self.on_guided(item_of(msg)))
            except Rejected as exc:
                self._ack(partner, exc.result)
            return
        if up is None or up["partner"] != partner:
            self.dropped += 1  # no upload from this partner: nothing asked for it
            return
        expected = len(up["items"])
        if msg.seq != expected:
            self.dropped += 1
            if msg.seq > expected:  # out of order: ask again for the one expected
                up["retries"] = 0
                self._request(now_s)
            return  # a repeat of one already stored: ignored
        try:
            item = item_of(msg)
            home, rules = self.home(), self.rules()
            check_item(item, home, rules, home_slot=item.seq == 0 and first_flown([item], home, rules) == 1)
        except Rejected as exc:
            self._reject(up["partner"], exc, msg.seq)
            return
        up["items"].append(item)
        up["retries"] = 0
        if len(up["items"]) < up["count"]:
            self._request(now_s)
            return
        self._upload = None
        try:
            self.accept(up["items"])
        except Rejected as exc:
            self._reject(partner, exc, None)
            return
        self._replace(up["items"])
        self.uploads += 1
        self._ack(partner, mavlink.MAV_MISSION_ACCEPTED)

    def _reject(self, partner, exc: Rejected, seq: int | None) -> None:
        self._upload = None
        self.rejected += 1
        self._ack(partner, exc.result)
        self.say(f"Mission rejected: {'' if seq is None else f'item {seq}: '}{exc}")

    def _clear(self) -> None:
        self.accept([])
        self._replace([])

    def _replace(self, items: list[Item]) -> None:
        self.items = list(items)
        self.opaque_id = zlib.crc32(repr(self.items).encode()) if self.items else 0

    # -- download, current -----------------------------------------------------------------
    def _send_item(self, partner, seq: int) -> None:
        if not 0 <= seq < len(self.items):
            self._ack(partner, mavlink.MAV_MISSION_INVALID_SEQUENCE)
            return
        it = self.items[seq]
        if seq == len(self.items) - 1:
            self.downloads += 1  # its last item sent (MAVProxy sends no MISSION_ACK after a download)
        self.send(mavlink.MAVLink_mission_item_int_message(
            *partner, it.seq, it.frame, it.command, it.current, it.autocontinue, it.param1, it.param2, it.param3,
            it.param4, it.x, it.y, it.z, MISSION))

    def _set_current(self, seq: int) -> None:
        why = self.on_set_current(seq)
        if why:
            self.say(f"Set current {seq} refused: {why}")

    def _ack(self, partner, result: int, mission_type: int = MISSION) -> None:
        self.send(mavlink.MAVLink_mission_ack_message(*partner, result, mission_type))
