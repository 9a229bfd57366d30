"""MAVLink 2 message signing: the key file, and what may arrive unsigned.

Key file: either 32 raw bytes, or 64 hexadecimal characters, or a passphrase (any other text,
stripped), which becomes SHA-256(passphrase) — the rule MAVProxy's ``signing setup`` and
QGroundControl use, so the same passphrase gives the same key. The file must not be readable
by group or others (like an ssh key): a looser mode is an error naming the file and the fix.

Policy when signing is on (docs/mavlink.md, docs/reliability.md): every frame this end sends is
signed; frames that can command — COMMAND_LONG, setpoints, anything not listed below — are
accepted only with a good signature; unsigned *telemetry* (the vehicle's state streams,
HEARTBEAT, RADIO_STATUS) is accepted when ``accept_unsigned_telemetry`` is true, because a
vehicle or radio that does not sign can still be flown, and these messages cannot command.
"""

from __future__ import annotations

import hashlib
import os
import stat
import time
from pathlib import Path

from airship_fc.errors import ConfigError
from airship_fc.mavlink import airship_dialect as mavlink

#: Messages that carry telemetry only (never a command): they may arrive unsigned.
TELEMETRY_IDS = frozenset(getattr(mavlink, f"MAVLINK_MSG_ID_{name}") for name in (
    "HEARTBEAT", "SYS_STATUS", "ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "RADIO_STATUS", "ODOMETRY",
    "AIRSHIP_STATE", "AIRSHIP_CONTROL_STATUS", "HOME_POSITION"))
#: MAVLink 2 signing timestamps count 10 µs units since 2015-01-01 00:00 UTC.
_EPOCH_2015 = 1420070400


def load_key(path: str | Path) -> bytes:
    """The 32-byte secret key from ``path`` (see the module doc)."""
    p = Path(path)
    try:
        st = p.stat()
        data = p.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"signing key file not found: {p}", key="service.signing_key_file") from None
    except OSError as exc:
        raise ConfigError(f"cannot read signing key file {p}: {exc.strerror}", key="service.signing_key_file") from None
    if os.name == "posix" and st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ConfigError(f"signing key file {p} is readable by others (mode {stat.S_IMODE(st.st_mode):o}); "
                          f"run: chmod 600 {p}", key="service.signing_key_file")
    if len(data) == 32:
        return data
    text = data.decode("utf-8", "replace").strip()
    if len(text) == 64 and all(c in "0123456789abcdefABCDEF" for c in text):
        return bytes.fromhex(text)
    if not text:
        raise ConfigError(f"signing key file {p} is empty", key="service.signing_key_file")
    return hashlib.sha256(text.encode()).digest()


def signing_timestamp(now_unix_s: float | None = None) -> int:
    return int(((time.time() if now_unix_s is None else now_unix_s) - _EPOCH_2015) * 1e5)


def enable_signing(mav, key: bytes, link_id: int = 0, accept_unsigned_telemetry: bool = True) -> None:
    """Sign every frame ``mav`` packs, and check every frame it parses."""
    s = mav.signing
    s.secret_key = key
    s.sign_outgoing = True
    s.link_id = link_id
    s.timestamp = signing_timestamp()
    # always a callback: pymavlink counts a refusal (reject_count) only when it asks one
    if accept_unsigned_telemetry:
        s.allow_unsigned_callback = lambda _mav, msg_id: msg_id in TELEMETRY_IDS
    else:
        s.allow_unsigned_callback = lambda _mav, msg_id: False


def signing_counters(mav) -> dict | None:
    s = mav.signing
    if s.secret_key is None:
        return None
    return {"signed_frames": s.sig_count, "good_signatures": s.goodsig_count, "bad_signatures": s.badsig_count,
            "unsigned_accepted": s.unsigned_count, "rejected": s.reject_count}
