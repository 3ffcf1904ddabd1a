"""MAVLink 2 message signing for ``fly`` and ``sim-vehicle`` (``--signing-key FILE``).

A signed link carries, after each frame, a 48-bit timestamp and the first 6 bytes of
SHA-256(key + frame + link id + timestamp) (mavlink/mavlink doc, "Message Signing"; pymavlink
``generator/mavgen_python.py``, ``MAVLinkSigning``). With a key set, a frame that is unsigned, badly
signed or replayed (a timestamp not newer than the last of its stream) is dropped by the parser and
counted; every frame sent is signed.

The key file holds the 32-byte secret key in one of three forms:

- 32 bytes, as they are (a binary file, as ``head -c 32 /dev/urandom > key`` writes it);
- 64 hexadecimal digits (whitespace around them ignored), as MAVSDK's and QGroundControl's key
  dialogs show it;
- ``passphrase:`` followed by a passphrase: the key is SHA-256 of the passphrase's bytes, as
  MAVProxy's ``signing setup PASSPHRASE`` derives it (ArduPilot/MAVProxy
  ``MAVProxy/modules/mavproxy_signing.py``, ``passphrase_to_key``), so one passphrase signs a
  MAVProxy session and a flight alike.

PX4 keeps its key in ``mavlink/mavlink-signing-key.bin`` on its storage, set by SETUP_SIGNING
(PX4-Autopilot ``src/modules/mavlink/mavlink_sign_control.cpp``); ArduPilot sets it the same way.
"""

from __future__ import annotations

import hashlib
import re
import time
from pathlib import Path

from swarmfield.errors import ScenarioError

__all__ = ["load_key", "sign_link", "signing_counts", "KEY_BYTES"]

KEY_BYTES = 32
#: The largest key file read (bytes): a passphrase line, with room.
MAX_KEY_FILE = 4096
_EPOCH = 1420070400  # 2015-01-01 UTC, MAVLink signing's epoch


def load_key(path: str | Path, option: str = "--signing-key") -> bytes:
    """The 32-byte key of a key file (module docstring); one line naming the problem otherwise."""
    p = Path(path)
    try:
        if not p.is_file():  # a FIFO would block the read for good, /dev/zero never end it
            what = "a folder" if p.is_dir() else "missing" if not p.exists() else "not a regular file"
            raise ScenarioError(option, f"{p}: {what}; give a key file")
        if p.stat().st_size > MAX_KEY_FILE:
            raise ScenarioError(option, f"{p}: {p.stat().st_size:,} bytes, far more than a key file")
        with open(p, "rb") as fh:
            raw = fh.read(MAX_KEY_FILE + 1)
    except OSError as err:
        raise ScenarioError(option, f"{p}: cannot read ({err.strerror or err})") from None
    if len(raw) == KEY_BYTES and not re.fullmatch(rb"\s*[0-9A-Fa-f]*\s*", raw):
        return raw
    try:
        text = raw.decode("utf-8").strip()
    except UnicodeDecodeError:
        text = None
    if text is not None and text.startswith("passphrase:"):
        phrase = text[len("passphrase:") :].strip()
        if not phrase:
            raise ScenarioError(option, f"{p}: the passphrase after 'passphrase:' is empty")
        return hashlib.sha256(phrase.encode("utf-8")).digest()
    if text is not None and re.fullmatch(r"[0-9A-Fa-f]{64}", text):
        return bytes.fromhex(text)
    if len(raw) == KEY_BYTES:
        return raw
    raise ScenarioError(
        option, f"{p}: expected a 32-byte key (binary), 64 hex digits, or 'passphrase: ...' ({len(raw)} bytes read)"
    )


def sign_link(mav, key: bytes, link_id: int = 0) -> None:
    """Sign what ``mav`` (a pymavlink MAVLink object) sends and accept only frames signed with ``key``."""
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    # Fail closed: an unsigned frame is refused, whatever it is. The callback only lets pymavlink
    # count the refusals (reject_count: unsigned and badly signed frames alike).
    mav.signing.allow_unsigned_callback = _refuse
    mav.signing.link_id = int(link_id)
    mav.signing.timestamp = int((max(time.time(), _EPOCH) - _EPOCH) * 100_000)  # 10 us units since 2015


def _refuse(_mav, _msgid) -> bool:
    return False


def signing_counts(mav) -> dict | None:
    """For a report: frames dropped unsigned, with a bad signature, or replayed (None: no key)."""
    s = mav.signing
    if s.secret_key is None:
        return None
    bad = int(s.badsig_count)  # wrong key, altered or replayed; each also refused through the callback
    return {"unsigned": max(int(s.reject_count) - bad, 0), "bad_signature": bad, "signed": int(s.goodsig_count)}
