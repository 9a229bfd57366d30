"""Test helpers: a plain pymavlink peer on a real UDP socket (127.0.0.1 only), and process
launchers for the SITL and the service."""

import json
import os
import socket
import subprocess
import sys
import time

from airship_fc.mavlink import airship_dialect as mavlink
from airship_fc.runtime.processes import LOOPBACK, free_port, wait_for_line

__all__ = ["LOOPBACK", "Peer", "finish", "free_port", "mavlink", "messages_in", "start", "start_service",
           "start_sitl", "summary", "wait_ready", "wait_until", "zenoh_endpoint"]


def free_tcp_port() -> int:
    return free_port(socket.SOCK_STREAM)


def zenoh_endpoint() -> str:
    return f"tcp/{LOOPBACK}:{free_tcp_port()}"


class Peer:
    """A MAVLink node on its own UDP socket: a ground station, or a fake vehicle."""

    def __init__(self, system_id=255, component_id=190, port=0, target=None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((LOOPBACK, port))
        self.port = self.sock.getsockname()[1]
        self.target = target
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.rx = mavlink.MAVLink(None)
        self.rx.robust_parsing = True

    def send(self, msg, to=None):
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.sock.sendto(buf, to or self.target)
        return buf

    def send_raw(self, data: bytes, to=None):
        self.sock.sendto(data, to or self.target)

    def receive(self, seconds: float, until=None):
        """Messages received for ``seconds`` (or until ``until(msg)`` is true); learns the
        sender's address as ``target`` if none is set."""
        out = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.sock.settimeout(max(0.001, end - time.monotonic()))
            try:
                data, addr = self.sock.recvfrom(65536)
            except socket.timeout:
                break
            if self.target is None:
                self.target = addr
            for m in self.rx.parse_buffer(data) or []:
                m._t_rx = time.monotonic()
                out.append(m)
                if until is not None and until(m):
                    return out
        return out

    def wait_service_home(self, timeout_s=20.0, service=(1, 1)):
        """Until the service knows home (it answers MAV_CMD_GET_HOME_POSITION ACCEPTED, FAILED
        while it does not: it takes the vehicle's HOME_POSITION, 1 Hz, once it has identified
        the vehicle); asked again at each HOME_POSITION from another component. Returns the
        service's HOME_POSITION."""
        def from_service(m, kind):
            return m.get_type() == kind and (m.get_srcSystem(), m.get_srcComponent()) == service

        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.send(mavlink.MAVLink_command_long_message(*service, mavlink.MAV_CMD_GET_HOME_POSITION, 0,
                                                           0, 0, 0, 0, 0, 0, 0))
            got = self.receive(5.0, until=lambda m: from_service(m, "COMMAND_ACK")
                               and m.command == mavlink.MAV_CMD_GET_HOME_POSITION)
            assert got and from_service(got[-1], "COMMAND_ACK"), "no COMMAND_ACK for GET_HOME_POSITION in 5 s"
            if got[-1].result == mavlink.MAV_RESULT_ACCEPTED:
                got = self.receive(5.0, until=lambda m: from_service(m, "HOME_POSITION"))
                assert got and from_service(got[-1], "HOME_POSITION"), "ACCEPTED, but no HOME_POSITION in 5 s"
                return got[-1]
            self.receive(max(0.0, end - time.monotonic()), until=lambda m: m.get_type() == "HOME_POSITION"
                         and (m.get_srcSystem(), m.get_srcComponent()) != service)
        raise AssertionError(f"the service did not know home within {timeout_s} s")

    def close(self):
        self.sock.close()


def start(module_args, **kw):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", *module_args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, **kw)


def wait_ready(proc, marker: str, timeout: float = 20.0) -> str:
    """Read the process's stderr until a line containing ``marker``; return that line."""
    return wait_for_line(proc, marker, timeout)


def start_sitl(port, *args, ready=True):
    proc = start(["sitl", "--listen", f"udpin:{LOOPBACK}:{port}", *args])
    if ready:
        wait_ready(proc, "listening on")
    return proc


def start_service(port, *args):
    """The service towards a vehicle on ``port``; its Zenoh telemetry on a free loopback port
    (so tests never collide with each other or with a running service on 7447)."""
    extra = [] if ("--zenoh-listen" in args or "--no-telemetry" in args) else ["--zenoh-listen", zenoh_endpoint()]
    return start(["airship_fc.cli", "run", "--connect", f"udpout:{LOOPBACK}:{port}", *extra, *args])


def finish(proc, timeout=60):
    """Wait for a process; return (returncode, stdout, stderr)."""
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    return proc.returncode, out, err


def stop_flight(fc, sitl=None):
    """Terminate the service (then the SITL) and wait for both: the service's (returncode,
    stdout, stderr), its stderr's tail printed (pytest shows it when the test fails)."""
    fc.terminate()
    rc, out, err = finish(fc)
    if sitl is not None:
        sitl.terminate()
        finish(sitl)
    print("service stderr:", err[-2000:])
    return rc, out, err


def summary(out: str) -> dict:
    return json.loads(out)


def wait_until(condition, what: str, timeout_s: float = 30.0, poll_s: float = 0.02):
    """Poll ``condition()`` until it returns something true (returned); fail naming ``what``."""
    end = time.monotonic() + timeout_s
    while True:
        value = condition()
        if value:
            return value
        assert time.monotonic() < end, f"not within {timeout_s} s: {what}"
        time.sleep(poll_s)


def messages_in(datagrams, name: str) -> list:
    """The messages called ``name`` in a list of raw datagrams (each parsed alone)."""
    rx = mavlink.MAVLink(None)
    rx.robust_parsing = True
    return [m for d in list(datagrams) for m in rx.parse_buffer(d) or [] if m.get_type() == name]
