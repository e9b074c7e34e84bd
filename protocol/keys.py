"""The MAVLink 2 signing secret: where it comes from, how it is made, how it is kept.

The 32-byte key is a secret shared by the GCS and its vehicles. It is read from a key file
(``--key-file`` or the ``LAWN_SWIPT_KEY_FILE`` variable) or from the ``LAWN_SWIPT_KEY``
variable, never from the scenario, and never written to a log. A key file holds the key as
64 hex digits on one line (what ``lawn-swipt keygen`` writes, mode 0600); a 32-byte binary
file is accepted too. ``LAWN_SWIPT_KEY`` holds 64 hex digits, or any other text taken as a
passphrase (SHA-256 of its UTF-8 bytes, the derivation MAVProxy and QGC use).

Also here: what the ``required`` policy lets through unsigned (:data:`UNSIGNED_ALLOWED_MESSAGES`,
PX4's list: HEARTBEAT and RADIO_STATUS, which neither end acts on unsigned); every other
message is dropped unsigned and counted. :data:`PROTECTED_MESSAGES` names what must never be
obeyed unsigned (commands, setpoints, parameters, missions, the simulation side channel).
"""

from __future__ import annotations

import argparse
import os
import secrets
import stat
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

from protocol.errors import ProtocolUserError
from protocol.mavlink.signing import FUTURE_WINDOW_TICKS, SigningConfig, SigningPolicy, signing_key_from_passphrase

__all__ = [
    "KEY_ENV",
    "KEY_FILE_ENV",
    "KEY_LEN_BYTES",
    "PROTECTED_MESSAGES",
    "UNSIGNED_ALLOWED_MESSAGES",
    "KeySource",
    "SigningKeyError",
    "add_signing_arguments",
    "generate_key",
    "key_from_text",
    "load_signing_key",
    "read_key_file",
    "signing_config",
    "unsigned_allowed_ids",
    "write_key_file",
]

KEY_ENV = "LAWN_SWIPT_KEY"
KEY_FILE_ENV = "LAWN_SWIPT_KEY_FILE"
KEY_LEN_BYTES = 32
#: Messages a vehicle must never obey unsigned under policy ``required`` (documentation and
#: tests: under ``required`` everything outside :data:`UNSIGNED_ALLOWED_MESSAGES` is refused).
PROTECTED_MESSAGES: frozenset[str] = frozenset(
    {
        "LAWN_SLOT_COMMAND",
        "LAWN_LINK_REPORT",
        "COMMAND_LONG",
        "MISSION_ITEM",
        "MISSION_COUNT",
        "MISSION_CLEAR_ALL",
        "MISSION_SET_CURRENT",
        "LAWN_TX_CONFIG",
        "LAWN_TX_BEAM",
        "LAWN_END_OF_RUN",
        "LAWN_END_OF_RUN_ACK",
        "SET_POSITION_TARGET_LOCAL_NED",
        "SET_POSITION_TARGET_GLOBAL_INT",
        "SET_ATTITUDE_TARGET",
        "COMMAND_INT",
        "PARAM_SET",
        "MISSION_ITEM_INT",
        "SET_MODE",
        "MANUAL_CONTROL",
        "RC_CHANNELS_OVERRIDE",
    }
)
#: What the parser accepts unsigned under ``required`` (PX4's allow-list): frames that can only
#: inform; neither the GCS nor a vehicle changes any state on an unsigned one.
UNSIGNED_ALLOWED_MESSAGES: frozenset[str] = frozenset({"HEARTBEAT", "RADIO_STATUS"})


class SigningKeyError(ProtocolUserError):
    """The signing key cannot be read, or is not 32 bytes (a user error)."""


@dataclass(frozen=True)
class KeySource:
    """A loaded key and where it came from (the source is safe to log; the key is not)."""

    key: bytes
    source: str

    def __repr__(self) -> str:  # never print the secret
        return f"KeySource(source={self.source!r}, key=<{len(self.key)} bytes>)"


def generate_key() -> bytes:
    """A fresh 32-byte key from the operating system's CSPRNG (a secret, not a simulation draw)."""
    return secrets.token_bytes(KEY_LEN_BYTES)


def key_from_text(text: str) -> bytes:
    """64 hex digits -> those 32 bytes; any other non-empty text -> SHA-256 passphrase key."""
    t = text.strip()
    if not t:
        raise SigningKeyError("empty signing key")
    if len(t) == 2 * KEY_LEN_BYTES:
        try:
            return bytes.fromhex(t)
        except ValueError:
            pass
    return signing_key_from_passphrase(t)


def read_key_file(path: str | Path) -> bytes:
    """The key in ``path``: 64 hex digits (one line) or exactly 32 raw bytes."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"{p}: cannot read signing key: {exc.strerror}") from None
    if len(raw) == KEY_LEN_BYTES and not all(0x20 <= b < 0x7F for b in raw):
        return raw
    try:
        text = raw.decode("ascii").strip()
        key = bytes.fromhex(text)
    except (UnicodeDecodeError, ValueError):
        raise SigningKeyError(f"{p}: not a signing key (expected 64 hex digits or 32 bytes)") from None
    if len(key) != KEY_LEN_BYTES:
        raise SigningKeyError(f"{p}: signing key must be 32 bytes, got {len(key)}")
    return key


def write_key_file(path: str | Path, key: bytes, *, overwrite: bool = False) -> Path:
    """Write ``key`` as hex to ``path``, created with mode 0600 (refuses to overwrite unless asked)."""
    if len(key) != KEY_LEN_BYTES:
        raise SigningKeyError(f"signing key must be 32 bytes, got {len(key)}")
    p = Path(path)
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if overwrite else os.O_EXCL)
    try:
        fd = os.open(p, flags, stat.S_IRUSR | stat.S_IWUSR)
    except FileExistsError:
        raise SigningKeyError(f"{p} exists: refusing to overwrite a key") from None
    except OSError as exc:
        raise SigningKeyError(f"{p}: cannot write signing key: {exc.strerror}") from None
    with os.fdopen(fd, "w") as fh:
        os.fchmod(fh.fileno(), stat.S_IRUSR | stat.S_IWUSR)
        fh.write(key.hex() + "\n")
    return p


def load_signing_key(key_file: str | Path | None = None, env: Mapping[str, str] | None = None) -> KeySource | None:
    """The key from ``key_file``, else ``$LAWN_SWIPT_KEY_FILE``, else ``$LAWN_SWIPT_KEY``; None if none."""
    e = os.environ if env is None else env
    if key_file is not None:
        return KeySource(read_key_file(key_file), f"file {key_file}")
    if e.get(KEY_FILE_ENV):
        return KeySource(read_key_file(e[KEY_FILE_ENV]), f"file ${KEY_FILE_ENV}")
    if e.get(KEY_ENV):
        return KeySource(key_from_text(e[KEY_ENV]), f"${KEY_ENV}")
    return None


def unsigned_allowed_ids(dialect: ModuleType, policy: SigningPolicy) -> frozenset[int]:
    """Message ids the parser accepts unsigned under ``required``: :data:`UNSIGNED_ALLOWED_MESSAGES`
    (read-only: neither process acts on them unsigned; unsigned requests get no reply, so no
    unsigned datagram draws an answer). Empty under the other policies (unused there)."""
    if policy != "required":
        return frozenset()
    mavlink_map = vars(dialect)["mavlink_map"]  # the generated module's id -> message class table
    return frozenset(i for i, cls in mavlink_map.items() if cls.msgname in UNSIGNED_ALLOWED_MESSAGES)


def add_signing_arguments(parser: argparse.ArgumentParser) -> None:
    """The signing options every process takes (``--key-file``, ``--signing``, ``--signing-base-ticks``)."""
    parser.add_argument(
        "--key-file",
        type=Path,
        default=None,
        metavar="FILE",
        help=f"32-byte signing key (default: ${KEY_FILE_ENV}, else ${KEY_ENV})",
    )
    parser.add_argument(
        "--signing",
        choices=("required", "optional", "off"),
        default="required",
        help="MAVLink 2 signing policy for the GCS-vehicle link (default required)",
    )
    parser.add_argument(
        "--signing-base-ticks",
        type=int,
        default=None,
        metavar="TICKS",
        help="sign with a counter from TICKS (10 us since 2015) instead of the wall clock: "
        "deterministic frames in lockstep",
    )


def signing_config(
    key: bytes,
    policy: SigningPolicy,
    *,
    link_id: int,
    dialect: ModuleType,
    base_ticks: int | None = None,
    peer_link_ids: frozenset[int] | None = None,
) -> SigningConfig:
    """A process's :class:`SigningConfig`: unsigned frames allowed per :data:`UNSIGNED_ALLOWED_MESSAGES`,
    timestamps more than :data:`FUTURE_WINDOW_TICKS` ahead of this clock refused, and signed
    frames on links outside ``peer_link_ids`` (when given) refused."""
    return SigningConfig(
        key,
        link_id=link_id,
        policy=policy,
        initial_timestamp_ticks=base_ticks,
        unsigned_allowed_ids=unsigned_allowed_ids(dialect, policy),
        max_future_ticks=FUTURE_WINDOW_TICKS,
        peer_link_ids=peer_link_ids,
    )
