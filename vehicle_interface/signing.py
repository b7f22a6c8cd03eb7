"""MAVLink 2 message signing as a transport layer, the one implementation both processes use.

Spec: mavlink.io/en/guide/message_signing.html (docs/protocol.md "Signing"). A signed packet has incompat flag
0x01 (the CRC covers it) and a 13-byte trailer: link_id (1 byte), timestamp (48 bits LE, 10 us units since
2015-01-01 00:00 UTC), signature = the first 6 bytes of SHA-256(secret_key + header + payload + CRC + link_id +
timestamp): byte for byte what pymavlink's `MAVLink.signing` produces (tests compare).

`Signer(key, link_id)`: sign(datagram) -> the datagram with every MAVLink 2 packet signed (timestamps strictly
increasing, max(wall clock, last + 1)). `Verifier(key, accept_unsigned, window_s, max_datagram_bytes)`:
check(datagram) -> the accepted part of the datagram (None: nothing accepted): a packet is accepted if its
signature is right and its timestamp is newer than the last of its (sysid, compid, link_id) stream (a new
stream: within window_s of the wall clock), or, unsigned, if its message id is in `accept_unsigned`; the first
packet that fails rejects it and the rest of the datagram (O(1) per junk datagram), counted by reason in
`rejected`. `SignedTransport(transport, signer, verifier)` is a Transport that signs what it sends and hands on
only what verifies. The key: `signing_key(path, environ)` from --signing-key-file or $SITL_SIGNING_KEY.
"""
from __future__ import annotations

import hashlib
import os
import struct
import time

from pymavlink.dialects.v20 import common as mavlink

from .mavlink2 import HEADER_LEN, crc16

KEY_ENV = "SITL_SIGNING_KEY"
KEY_BYTES = 32
EPOCH_2015_S = 1420070400                   # 2015-01-01 00:00:00 UTC, the signing timestamps' origin
UNITS_PER_S = 100_000                       # timestamps count 10 us units
SIGNATURE_LEN = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN     # 13
NEW_STREAM_WINDOW_S = 60.0
# what a GCS may send the plant unsigned when signing is on: reads only (no command, no PARAM_SET, no setpoint)
GCS_READ_ONLY_MSG_IDS = frozenset((mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
                                   mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST,
                                   mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST))
REJECT_REASONS = ("unsigned", "bad_signature", "replayed", "old_timestamp", "malformed", "oversized")

_MARKER = mavlink.PROTOCOL_MARKER_V2
_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
_MAP = mavlink.mavlink_map
_CRC = struct.Struct("<H")
_TS = struct.Struct("<Q")
_sha256 = hashlib.sha256


class SigningError(ValueError):
    """A signing key that cannot be used (one line naming where it came from)."""


def parse_key(data: bytes, source: str) -> bytes:
    """32 raw bytes, or 64 hex digits (surrounding whitespace ignored) -> the 32-byte key."""
    if len(data) == KEY_BYTES:
        return bytes(data)
    text = data.strip()
    if len(text) == 2 * KEY_BYTES:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise SigningError(f"{source}: a signing key is 32 raw bytes or 64 hex digits, got {len(data)} bytes")


def signing_key(path: str | None, environ=os.environ) -> bytes | None:
    """The key from the file `path` (--signing-key-file), else from $SITL_SIGNING_KEY (64 hex digits), else None
    (no signing). Never from a command-line value: argv is visible to every user of the machine."""
    if path is not None:
        try:
            with open(path, "rb") as fh:
                data = fh.read(4 * KEY_BYTES + 1)
        except OSError as exc:
            raise SigningError(f"cannot read the signing key file {path}: {exc.strerror or exc}") from None
        return parse_key(data, path)
    text = environ.get(KEY_ENV)
    if text is None or text == "":
        return None
    return parse_key(text.encode("ascii", "replace"), f"${KEY_ENV}")


def new_key() -> bytes:
    return os.urandom(KEY_BYTES)


def now_units(clock=time.time) -> int:
    """The signing clock: 10 us units since 2015-01-01 UTC."""
    return int((clock() - EPOCH_2015_S) * UNITS_PER_S)


_EXTRA = [bytes((i,)) for i in range(256)]


def _crc(data, start: int, body_end: int, crc_extra: int) -> int:
    return crc16(_EXTRA[crc_extra], crc16(data[start + 1:body_end], 0xFFFF))


if crc16 is None:                           # pragma: no cover - fastcrc is a dependency
    def _crc(data, start, body_end, crc_extra):         # noqa: F811
        x = mavlink.x25crc(bytes(data[start + 1:body_end]))
        x.accumulate(_EXTRA[crc_extra])
        return x.crc


class Signer:
    """Signs the MAVLink 2 packets of outgoing datagrams for one link (`link_id`)."""

    def __init__(self, key: bytes, link_id: int = 0, clock=time.time):
        if len(key) != KEY_BYTES:
            raise SigningError(f"a signing key is {KEY_BYTES} bytes, got {len(key)}")
        self.key, self.link_id, self.clock = bytes(key), link_id & 0xFF, clock
        self._link_byte = bytes((self.link_id,))
        self.timestamp = 0                  # the last timestamp sent
        self.signed = 0

    def sign_packet(self, packet: bytes, timestamp: int) -> bytes:
        """One unsigned MAVLink 2 packet -> signed with this timestamp (incompat flag set, CRC recomputed)."""
        body_end = len(packet) - 2
        cls = _MAP.get(packet[7] | (packet[8] << 8) | (packet[9] << 16))
        if cls is None:
            raise ValueError("cannot sign a message id outside the dialect (its CRC_EXTRA is unknown)")
        head = packet[:2] + bytes((packet[2] | _SIGNED,)) + packet[3:body_end]
        body = head + _CRC.pack(_crc(head, 0, body_end, cls.crc_extra)) + self._link_byte + _TS.pack(timestamp)[:6]
        return body + _sha256(self.key + body).digest()[:6]

    def sign(self, datagram: bytes) -> bytes:
        """Every unsigned MAVLink 2 packet of the datagram signed, timestamps increasing by at least 1 each;
        anything else (already signed, not MAVLink 2) passes unchanged."""
        out = []
        i, n = 0, len(datagram)
        ts = max(now_units(self.clock), self.timestamp + 1)
        while i < n:
            if datagram[i] != _MARKER or n - i < HEADER_LEN + 2:
                out.append(datagram[i:])
                break
            incompat = datagram[i + 2]
            end = i + HEADER_LEN + datagram[i + 1] + 2 + (SIGNATURE_LEN if incompat & _SIGNED else 0)
            if incompat & _SIGNED or end > n:
                out.append(datagram[i:end])
            else:
                out.append(self.sign_packet(datagram[i:end], ts))
                self.timestamp = ts
                ts += 1
                self.signed += 1
            i = end
        return b"".join(out)


class Verifier:
    """Checks the signatures and timestamps of incoming datagrams for one key (replay state per stream)."""

    def __init__(self, key: bytes, accept_unsigned=frozenset(), window_s: float = NEW_STREAM_WINDOW_S,
                 max_datagram_bytes: int | None = None, clock=time.time):
        if len(key) != KEY_BYTES:
            raise SigningError(f"a signing key is {KEY_BYTES} bytes, got {len(key)}")
        self.key = bytes(key)
        self.accept_unsigned = frozenset(accept_unsigned)
        self.window_units = int(window_s * UNITS_PER_S)
        self.max_bytes = max_datagram_bytes
        self.clock = clock
        self.streams: dict = {}             # (sysid, compid, link_id) -> last accepted timestamp
        self.accepted = 0                   # signed packets accepted
        self.unsigned_accepted = 0          # unsigned packets of accept_unsigned
        self.rejected = dict.fromkeys(REJECT_REASONS, 0)

    def _reject(self, reason: str, kept):
        self.rejected[reason] += 1
        return b"".join(kept) if kept else None

    def check(self, datagram):
        """The accepted packets of one datagram (the datagram itself if all are), None if none is."""
        n = len(datagram)
        if self.max_bytes is not None and n > self.max_bytes:
            return self._reject("oversized", ())
        kept = []
        i = 0
        key, streams = self.key, self.streams
        while i < n:
            if datagram[i] != _MARKER or n - i < HEADER_LEN + 2:
                return self._reject("malformed", kept)
            incompat = datagram[i + 2]
            end = i + HEADER_LEN + datagram[i + 1] + 2
            if not incompat & _SIGNED:
                msg_id = datagram[i + 7] | (datagram[i + 8] << 8) | (datagram[i + 9] << 16)
                if end > n or msg_id not in self.accept_unsigned:
                    return self._reject("unsigned" if end <= n else "malformed", kept)
                self.unsigned_accepted += 1
                kept.append(datagram[i:end])
                i = end
                continue
            end += SIGNATURE_LEN
            if end > n:
                return self._reject("malformed", kept)
            if _sha256(key + datagram[i:end - 6]).digest()[:6] != datagram[end - 6:end]:
                return self._reject("bad_signature", kept)
            ts = _TS.unpack(datagram[end - 12:end - 6] + b"\0\0")[0]
            stream = (datagram[i + 5], datagram[i + 6], datagram[end - 13])
            last = streams.get(stream)
            if last is None:
                if abs(ts - now_units(self.clock)) > self.window_units:
                    return self._reject("old_timestamp", kept)
            elif ts <= last:
                return self._reject("replayed", kept)
            streams[stream] = ts
            self.accepted += 1
            kept.append(datagram[i:end])
            i = end
        return datagram

    def stats(self) -> dict:
        return {"enabled": True, "accepted_signed": self.accepted, "accepted_unsigned": self.unsigned_accepted,
                "rejected": sum(self.rejected.values()), "rejected_by_reason": dict(self.rejected)}


class SignedTransport:
    """A Transport that signs every datagram it sends and passes on only the verified part of what it receives
    (the wrapped transport's other attributes, e.g. address, send_errors, spin_wait_s, are its own)."""

    def __init__(self, transport, signer: Signer, verifier: Verifier):
        self.inner, self.signer, self.verifier = transport, signer, verifier

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def send(self, data: bytes, addr=None) -> None:
        self.inner.send(self.signer.sign(data), addr)

    def _verified(self, batch) -> list:
        check = self.verifier.check
        out = []
        for data, src in batch:
            ok = check(data)
            if ok is not None:
                out.append((ok, src))
        return out

    def recv(self, timeout_s: float) -> list:
        """As the wrapped recv; a batch that is all rejected does not end the wait early."""
        mono = time.monotonic
        end = mono() + timeout_s
        while True:
            batch = self.inner.recv(timeout_s)
            if not batch:
                return []
            out = self._verified(batch)
            if out:
                return out
            timeout_s = end - mono()
            if timeout_s <= 0.0:
                return []

    def recv_pending(self, limit: int) -> list:
        return self._verified(self.inner.recv_pending(limit))

    def signing_stats(self) -> dict:
        return dict(self.verifier.stats(), signed_sent=self.signer.signed)


def signed(transport, key: bytes | None, accept_unsigned=frozenset(), link_id: int = 0,
           max_datagram_bytes: int | None = None):
    """`transport` wrapped in signing with `key` (None: unchanged, unsigned)."""
    if key is None:
        return transport
    return SignedTransport(transport, Signer(key, link_id),
                           Verifier(key, accept_unsigned, max_datagram_bytes=max_datagram_bytes))


def cost_per_frame_us(n: int = 20000) -> dict:
    """CPU microseconds to sign and to verify one lockstep frame's traffic (HIGHRES_IMU + ODOMETRY one way,
    SET_ACTUATOR_CONTROL_TARGET back), in this process: the work signing adds to a frame's critical path."""
    mav = mavlink.MAVLink(None, 1, 1)
    frame = bytes(mavlink.MAVLink_highres_imu_message(1, 0, 0, -9.81, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 63, 0).pack(mav)) \
        + bytes(mavlink.MAVLink_odometry_message(1, 1, 1, 0, 0, -2, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, [0.0] * 21,
                                                 [0.0] * 21, 0, 0, 0).pack(mav))
    answer = bytes(mavlink.MAVLink_set_actuator_control_target_message(1, 0, 1, 1, [0.5] * 8).pack(mav))
    key = new_key()
    signer, verifier = Signer(key), Verifier(key)
    perf = time.perf_counter
    t0 = perf()
    signed_data = [(signer.sign(frame), signer.sign(answer)) for _ in range(n)]
    t1 = perf()
    for f, a in signed_data:
        verifier.check(f)
        verifier.check(a)
    t2 = perf()
    assert verifier.accepted == 3 * n
    return {"sign_us": 1e6 * (t1 - t0) / n, "verify_us": 1e6 * (t2 - t1) / n}


def signing_stats(transport) -> dict:
    """What a process's summary says about signing: the counts, or {'enabled': False}."""
    return transport.signing_stats() if isinstance(transport, SignedTransport) else {"enabled": False}


def add_signing_argument(parser) -> None:
    """--signing-key-file, the same in both processes' CLIs."""
    parser.add_argument("--signing-key-file", metavar="PATH",
                        help=f"MAVLink 2 signing key: a file of 32 raw bytes or 64 hex digits (default: "
                             f"${KEY_ENV} as 64 hex digits if set, else no signing; never a value on the "
                             f"command line)")
