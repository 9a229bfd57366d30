"""A loopback UDP proxy between the service and the vehicle that injects link faults.

The service connects to ``proxy.port``; the proxy talks to the vehicle at ``vehicle_port``.
Per direction (``"up"``: service -> vehicle, ``"down"``: vehicle -> service) it can drop,
duplicate and delay datagrams (a random delay reorders them), seeded. ``inject_down`` sends
bytes to the service as if from the vehicle. Every service -> vehicle datagram is kept in
``up_datagrams`` so a test can check what the service really sent.
"""

from __future__ import annotations

import heapq
import random
import select
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass

LOOPBACK = "127.0.0.1"


@dataclass
class Faults:
    loss: float = 0.0  # probability a datagram is dropped
    duplicate: float = 0.0  # probability it is sent twice
    delay_s: float = 0.0  # fixed delay
    jitter_s: float = 0.0  # extra uniform delay in [0, jitter_s): reorders when > the datagram spacing


class UdpProxy:
    def __init__(self, vehicle_port: int, seed: int = 0):
        self.vehicle = (LOOPBACK, vehicle_port)
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind((LOOPBACK, 0))
        self.port = self.front.getsockname()[1]
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind((LOOPBACK, 0))
        self.service = None  # learned from the first datagram
        self.faults = {"up": Faults(), "down": Faults()}
        self.counts = {d: {"in": 0, "dropped": 0, "duplicated": 0} for d in ("up", "down")}
        self.up_datagrams: list[bytes] = []
        self.down_recent: deque = deque(maxlen=8)  # the vehicle's newest datagrams (even while paused)
        self.paused = False  # drop everything in both directions (a link outage)
        self._rng = random.Random(seed)
        self._queue: list = []  # (due, seq, sock, data, addr)
        self._seq = 0
        self._lock = threading.Lock()
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _schedule(self, direction: str, data: bytes) -> None:
        f = self.faults[direction]
        c = self.counts[direction]
        c["in"] += 1
        if self.paused or self._rng.random() < f.loss:
            c["dropped"] += 1
            return
        copies = 2 if self._rng.random() < f.duplicate else 1
        c["duplicated"] += copies - 1
        sock, addr = (self.back, self.vehicle) if direction == "up" else (self.front, self.service)
        if addr is None:
            return
        now = time.monotonic()
        with self._lock:
            for _ in range(copies):
                due = now + f.delay_s + (self._rng.random() * f.jitter_s if f.jitter_s else 0.0)
                self._seq += 1
                heapq.heappush(self._queue, (due, self._seq, sock, data, addr))

    def inject_down(self, data: bytes) -> None:
        if self.service is not None:
            self.front.sendto(data, self.service)

    def _run(self) -> None:
        while not self._stop:
            with self._lock:
                timeout = max(0.0, self._queue[0][0] - time.monotonic()) if self._queue else 0.05
            ready, _, _ = select.select([self.front, self.back], [], [], min(timeout, 0.05))
            for s in ready:
                try:
                    data, addr = s.recvfrom(65536)
                except OSError:
                    continue
                if s is self.front:
                    self.service = addr
                    self.up_datagrams.append(data)
                    self._schedule("up", data)
                else:
                    self.down_recent.append(data)
                    self._schedule("down", data)
            now = time.monotonic()
            while True:
                with self._lock:
                    if not self._queue or self._queue[0][0] > now:
                        break
                    _, _, sock, data, addr = heapq.heappop(self._queue)
                try:
                    sock.sendto(data, addr)
                except OSError:
                    pass

    def close(self) -> None:
        self._stop = True
        self._thread.join(timeout=2.0)
        self.front.close()
        self.back.close()
