"""``lawn-swipt mavlink info``: the generated dialect, our message ids and frame lengths (D);
``lawn-swipt mavlink xml``: the path of the dialect's XML (for mavlogdump, MAVExplorer, mavgen)."""

from __future__ import annotations

import argparse
import json

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "mavlink", help="inspect the MAVLink dialect", description="Inspect the lawn_swipt MAVLink dialect."
    )
    sub = parser.add_subparsers(dest="mavlink_command", metavar="ACTION", required=True)
    info = sub.add_parser(
        "info",
        help="dialect hash, cache path, our messages and their frame lengths",
        description="Generate (if needed) and describe the dialect: ids, max frame bits unsigned/signed.",
    )
    info.add_argument("--json", action="store_true", help="print JSON")
    info.set_defaults(func=_info)
    xml = sub.add_parser(
        "xml",
        help="print the path of the dialect's XML file (lawn_swipt.xml)",
        description="Print the path of protocol/data/lawn_swipt.xml, the dialect (it includes common.xml). "
        "Copied next to pymavlink's common.xml (its dialects/v20 folder) it lets mavlogdump.py --dialect "
        "lawn_swipt and MAVExplorer (MAVLINK_DIALECT=lawn_swipt) decode the LAWN_* messages; see the README.",
    )
    xml.set_defaults(func=_xml)


def _xml(args: argparse.Namespace) -> int:
    from protocol.mavlink.dialect import dialect_xml_path

    print(dialect_xml_path())
    return 0


def _info(args: argparse.Namespace) -> int:
    from protocol.mavlink import MESSAGE_ID_RANGE, command_frame_bits, load_dialect
    from protocol.mavlink.codec import CRC_LEN_BYTES, HEADER_LEN_BYTES
    from protocol.mavlink.signing import SIGNATURE_LEN_BYTES

    d = load_dialect()
    info = d.LAWN_DIALECT_INFO
    messages = []
    for msg_id, cls in sorted(d.mavlink_map.items()):
        if MESSAGE_ID_RANGE[0] <= msg_id <= MESSAGE_ID_RANGE[1]:
            frame = HEADER_LEN_BYTES + cls.unpacker.size + CRC_LEN_BYTES
            messages.append(
                {
                    "id": msg_id,
                    "name": cls.msgname,
                    "payload_bytes": cls.unpacker.size,
                    "max_frame_bits": 8 * frame,
                    "max_signed_frame_bits": 8 * (frame + SIGNATURE_LEN_BYTES),
                }
            )
    out = {
        "dialect": info.name,
        "xml": info.xml_path,
        "xml_sha256": info.xml_sha256,
        "cache_key": info.cache_key,
        "module": info.module_path,
        "pymavlink": info.pymavlink_version,
        "id_range": list(MESSAGE_ID_RANGE),
        "command_frame_bits": command_frame_bits(False, d),
        "command_frame_bits_signed": command_frame_bits(True, d),
        "messages": messages,
    }
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"dialect {info.name} (pymavlink {info.pymavlink_version}), ids {MESSAGE_ID_RANGE[0]}-{MESSAGE_ID_RANGE[1]}")
    print(f"  xml sha256 {info.xml_sha256[:16]}..., module {info.module_path}")
    print(
        f"  D (LAWN_SLOT_COMMAND frame): {out['command_frame_bits']} bits, {out['command_frame_bits_signed']} bits signed"
    )
    for m in messages:
        print(
            f"  {m['id']} {m['name']}: payload {m['payload_bytes']} B, frame <= {m['max_frame_bits']} bits ({m['max_signed_frame_bits']} signed)"
        )
    return 0
