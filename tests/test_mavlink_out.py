"""``--mavlink-out`` as a common-dialect tool sees it: no sequence gap, no frame it cannot decode.

A short SITL run streams to two outputs at once: one read by pymavlink's own
``mavutil.mavlink_connection("udpin:...")`` with the common dialect (its ``mav_loss`` is the
"N lost" MAVProxy shows), one asked for the LAWN_* messages too and read with the project's
codec. Each output numbers its own frames, so both show consecutive sequence numbers per
vehicle. Then the run's frames exported as a tlog decode with pymavlink's ``mavlogdump.py
--dialect lawn_swipt`` once the dialect's XML sits beside pymavlink's common.xml, as the README
says (done here in a private copy of pymavlink, not the installed one).
"""

from __future__ import annotations

import itertools
import os
import shutil
import socket
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil

from lawn_swipt.kit import resolve_scenario
from lawn_swipt.launch import RunOptions, SitlRun
from lawn_swipt.ports import reserve_udp_port
from protocol.mavlink import MavCodec
from protocol.mavlink.dialect import MESSAGE_ID_RANGE, dialect_xml_path, pymavlink_definitions_dir
from tests.waits import scaled_s

_RCVBUF = 4 << 20  # far above what a 2 s run sends (~30 kB an output): no kernel drop can fake a gap


def _read_common(conn: Any, stop: threading.Event, got: list[Any]) -> None:
    while not stop.is_set():
        msg = conn.recv_match(blocking=True, timeout=0.2)
        if msg is not None:
            got.append(msg)


def _read_raw(sock: socket.socket, stop: threading.Event, got: list[bytes]) -> None:
    while not stop.is_set():
        try:
            data, _ = sock.recvfrom(65535)
        except TimeoutError:
            continue
        got.append(data)


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    run_dir = tmp_path_factory.mktemp("mavout") / "run"
    with reserve_udp_port() as common_port, reserve_udp_port() as lawn_port:
        conn = mavutil.mavlink_connection(common_port.endpoint("udpin"), dialect="common", source_system=250)
        conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, _RCVBUF)
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        raw.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, _RCVBUF)
        raw.bind(("127.0.0.1", lawn_port.port))
        raw.settimeout(0.2)
        stop = threading.Event()
        common: list[Any] = []
        lawn: list[bytes] = []
        threads = [
            threading.Thread(target=_read_common, args=(conn, stop, common), daemon=True),
            threading.Thread(target=_read_raw, args=(raw, stop, lawn), daemon=True),
        ]
        for t in threads:
            t.start()
        try:
            # the common output as a user's --mavlink-out, the lawn one as the kit's tap is given
            options = RunOptions(
                duration_s=2.0,
                mavlink_out=(common_port.endpoint("udpout"),),
                mavlink_tap=(lawn_port.endpoint("udpout"),),
            )
            with SitlRun(resolve_scenario(None, 2), run_dir, options) as run:
                assert run.wait(timeout_s=scaled_s(120)) == 0
        finally:
            stop.set()
            for t in threads:
                t.join(5)
            raw.close()
            conn.close()
    return {"run_dir": run_dir, "common": common, "lawn": lawn, "loss": conn.mav_loss, "count": conn.mav_count}


def test_common_output_has_no_gap_and_only_common_messages(flown: dict[str, Any]) -> None:
    msgs = flown["common"]
    assert flown["count"] > 0 and flown["loss"] == 0  # what MAVProxy reports as "0 lost, 0.0 % loss"
    assert all(m.get_type() != "BAD_DATA" and m.get_msgId() >= 0 for m in msgs)  # nothing unknown to common.xml
    assert all(m.get_msgId() < MESSAGE_ID_RANGE[0] for m in msgs)
    by_sys: dict[int, list[int]] = {}
    for m in msgs:
        by_sys.setdefault(m.get_srcSystem(), []).append(m.get_seq())
    assert set(by_sys) == {1, 2}
    for seqs in by_sys.values():
        assert seqs[0] == 0 and len(seqs) > 50  # the output's own count, from its first frame
        assert all((b - a) % 256 == 1 for a, b in itertools.pairwise(seqs)), seqs


def test_lawn_output_carries_the_link_reports_without_a_gap(flown: dict[str, Any]) -> None:
    codec = MavCodec(250, 1)
    seqs: dict[int, list[int]] = {}
    names: set[str] = set()
    for data in flown["lawn"]:
        for rx in codec.parse_datagram(data).received:
            seqs.setdefault(rx.system_id, []).append(rx.seq)
            names.add(rx.name)
    assert "LAWN_LINK_REPORT" in names and "HEARTBEAT" in names
    assert set(seqs) == {1, 2}
    for s in seqs.values():
        assert s[0] == 0 and all((b - a) % 256 == 1 for a, b in itertools.pairwise(s)), s


def _private_pymavlink(dest: Path) -> Path:
    """A copy of the installed pymavlink without its generated dialects (the tools, the
    generator and the XML that ours includes), for a dialect to be generated into."""
    src = pymavlink_definitions_dir().parent.parent
    keep_xml = {"common.xml", "standard.xml", "minimal.xml"}

    def ignore(folder: str, names: list[str]) -> set[str]:
        here = Path(folder)
        if here == src / "dialects" / "v10":
            return set(names) - {"__init__.py"}
        if here == src / "dialects" / "v20":
            return {n for n in names if n not in keep_xml and n != "__init__.py"}
        return {n for n in names if n == "__pycache__"}

    shutil.copytree(src, dest / "pymavlink", ignore=ignore)
    return dest / "pymavlink"


def test_mavlogdump_decodes_lawn_messages_with_the_dialect_xml(flown: dict[str, Any], tmp_path: Path) -> None:
    tlog = tmp_path / "run.tlog"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).resolve().parents[1])])}
    export = [sys.executable, "-m", "lawn_swipt", "export-tlog", str(flown["run_dir"]), "-o", str(tlog)]
    subprocess.run(export, check=True, env=env, capture_output=True, timeout=scaled_s(120))
    pkg = _private_pymavlink(tmp_path / "site")
    xml = subprocess.run(
        [sys.executable, "-m", "lawn_swipt", "mavlink", "xml"], check=True, env=env, capture_output=True, text=True
    ).stdout.strip()
    assert Path(xml) == dialect_xml_path()
    shutil.copy(xml, pkg / "dialects" / "v20")  # the README's one step
    dump = subprocess.run(
        [
            sys.executable,
            str(pkg / "tools" / "mavlogdump.py"),
            "--dialect",
            "lawn_swipt",
            "--types",
            "LAWN_*",
            str(tlog),
        ],
        env={**os.environ, "PYTHONPATH": str(pkg.parent), "MAVLINK_DIALECT": "lawn_swipt"},
        capture_output=True,
        text=True,
        timeout=scaled_s(300),
    )
    assert dump.returncode == 0, dump.stderr
    lines = dump.stdout.splitlines()
    assert any("LAWN_LINK_REPORT" in line and "harvested_power_w" in line for line in lines), dump.stdout[-2000:]
    assert any("LAWN_SLOT_COMMAND" in line for line in lines)
    # MAVExplorer sets MAVLINK20 and reads the log with mavutil's dialect of MAVLINK_DIALECT
    explore = (
        "import sys; from pymavlink import mavutil; log = mavutil.mavlink_connection(sys.argv[1]); "
        "m = log.recv_match(type='LAWN_LINK_REPORT'); print(mavutil.current_dialect, m.get_type(), m.slot)"
    )
    seen = subprocess.run(
        [sys.executable, "-c", explore, str(tlog)],
        env={**os.environ, "PYTHONPATH": str(pkg.parent), "MAVLINK_DIALECT": "lawn_swipt", "MAVLINK20": "1"},
        capture_output=True,
        text=True,
        timeout=scaled_s(120),
    )
    assert seen.returncode == 0 and seen.stdout.split()[:2] == ["lawn_swipt", "LAWN_LINK_REPORT"], seen.stderr


def _mavproxy_command() -> list[str]:
    script = shutil.which("mavproxy.py") or str(Path(sys.executable).with_name("mavproxy.py"))
    return [script] if Path(script).exists() else [sys.executable, "-m", "MAVProxy.mavproxy"]


def test_mavproxy_counts_no_loss_on_the_output(tmp_path: Path) -> None:
    """MAVProxy itself (the test extra's), reading the default --mavlink-out headless (commands
    on its stdin): its `link` line says 0 lost. (With ``--mavlink-out-dialect lawn`` the same
    run shows ~18 % "loss": MAVProxy with common.xml cannot decode the LAWN_* frames and counts
    the sequence numbers they took as lost, the false loss the default output avoids.)"""
    pytest.importorskip("MAVProxy")
    with reserve_udp_port() as port:
        proxy = subprocess.Popen(
            [
                *_mavproxy_command(),
                f"--master=udpin:127.0.0.1:{port.port}",
                "--mav20",
                "--dialect=common",
                "--default-modules=link",
                "--streamrate=-1",
                f"--state-basedir={tmp_path}",
            ],
            cwd=tmp_path,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        assert proxy.stdin is not None and proxy.stdout is not None
        try:
            options = RunOptions(duration_s=3.0, mavlink_out=(port.endpoint("udpout"),), signing="off")
            with SitlRun(resolve_scenario(None, 2), tmp_path / "run", options) as run:
                assert run.wait(timeout_s=scaled_s(120)) == 0
            proxy.stdin.write("link\n")
            proxy.stdin.flush()
            line = ""
            while "% loss" not in line:  # bounded by the process's end below if MAVProxy never answers
                line = proxy.stdout.readline()
                assert line, "MAVProxy ended without a link line"
        finally:
            proxy.terminate()
            try:
                proxy.wait(timeout=scaled_s(20))
            except subprocess.TimeoutExpired:
                proxy.kill()
                proxy.wait()
    packets = int(line.split("(")[1].split(" packets")[0])
    lost = int(line.split(" lost")[0].rsplit(" ", 1)[1])
    assert packets > 100 and lost == 0, line  # "link 1 OK (N packets, ..., 0 lost, 0.0% loss, ...)"
