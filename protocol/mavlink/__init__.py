"""The MAVLink dialect of this project and the one adapter to pymavlink.

This subpackage is the only code of the project that imports pymavlink. It generates the
``lawn_swipt`` dialect (``protocol/data/lawn_swipt.xml``, which includes common.xml) with
mavgen on first use, encodes and parses MAVLink 2 frames (with signing), carries the
channel emulator's side-channel transmit configuration, and moves datagrams over UDP.
"""

from protocol.mavlink.codec import (
    MavCodec,
    ParseResult,
    ParseStats,
    command_frame_bits,
    frame_bits,
    message_to_dict,
    side_channel_datagram_bytes,
)
from protocol.mavlink.dialect import DIALECT_NAME, MESSAGE_ID_RANGE, DialectInfo, dialect_info, load_dialect
from protocol.mavlink.errors import EndpointError, MavlinkError
from protocol.mavlink.messages import (
    END_OF_RUN,
    END_OF_RUN_ACK,
    GCS_COMPONENT_ID,
    GCS_SYSTEM_ID,
    LINK_REPORT,
    SLOT_COMMAND,
    TX_BEAM,
    TX_CONFIG,
    LinkReport,
    SlotCommand,
)
from protocol.mavlink.received import MavMessage, Received
from protocol.mavlink.signing import (
    SignatureVerdict,
    SignatureVerifier,
    SigningConfig,
    SigningPolicy,
    signing_key_from_passphrase,
)
from protocol.mavlink.transport import Address, Transport, UdpEndpoint, UdpTransport, parse_endpoint
from protocol.mavlink.txconfig import TxConfig, TxConfigAssembler, energy_beams_from_covariance, split_datagrams

__all__ = [
    "DIALECT_NAME",
    "END_OF_RUN",
    "END_OF_RUN_ACK",
    "GCS_COMPONENT_ID",
    "GCS_SYSTEM_ID",
    "LINK_REPORT",
    "MESSAGE_ID_RANGE",
    "SLOT_COMMAND",
    "TX_BEAM",
    "TX_CONFIG",
    "Address",
    "DialectInfo",
    "EndpointError",
    "LinkReport",
    "MavCodec",
    "MavMessage",
    "MavlinkError",
    "ParseResult",
    "ParseStats",
    "Received",
    "SignatureVerdict",
    "SignatureVerifier",
    "SigningConfig",
    "SigningPolicy",
    "SlotCommand",
    "Transport",
    "TxConfig",
    "TxConfigAssembler",
    "UdpEndpoint",
    "UdpTransport",
    "command_frame_bits",
    "dialect_info",
    "energy_beams_from_covariance",
    "frame_bits",
    "load_dialect",
    "message_to_dict",
    "parse_endpoint",
    "side_channel_datagram_bytes",
    "signing_key_from_passphrase",
    "split_datagrams",
]
