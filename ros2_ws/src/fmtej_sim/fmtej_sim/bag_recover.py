"""
``fmtej-bag-recover``: a readable bag from one whose recorder was killed (issue #15, item 5).

A recorder killed with SIGKILL (or by a power loss, or a full disk) writes no summary, no
footer and no metadata.yaml: its MCAP file holds the chunks flushed so far (the rosbags writer
flushes one every 1 MiB of messages) and maybe the start of one more, and no reader here opens
it (rosbags reads the footer first). This command scans the file record by record from the
start (the MCAP layout: https://mcap.dev/spec), keeps every schema, channel and message of the
complete chunks (and of complete records outside chunks), stops at the first record that is
cut short, and writes what it found as a new bag beside the old one (the old one is never
changed), with metadata.yaml and :data:`fmtej_sim.bag_integrity.INTEGRITY_FILE`, so that
``fmtej-analyze`` reads it. What was in the recorder's memory when it died is lost: up to one
chunk (1 MiB of messages; about 1 s of the sim graph's default topics).

A sqlite3 bag cannot be recovered this way: the rosbags writer commits its one transaction at
close, so after a SIGKILL the database holds no message at all.

Usage: ``fmtej-bag-recover BAG [--out NEW_BAG]`` (default ``BAG_recovered``). Exit status 0
when messages were recovered, 1 when the file held none, 2 on bad input.
"""

import argparse
from dataclasses import dataclass, field
import io
from pathlib import Path
import struct
import sys

from fmtej_sim.bag_integrity import Digest, write_integrity
from fmtej_sim.bag_types import fmtej_typestore
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.rosbag2.metadata import parse_qos

MAGIC = b'\x89MCAP0\r\n'
OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x03, 0x04, 0x05, 0x06
OP_DATA_END, OP_FOOTER = 0x0F, 0x02
BAG_VERSION = 9


class RecoverError(ValueError):
    """Input this command cannot work on; the message says why."""


@dataclass
class Scan:
    """What a scan of an MCAP file found."""

    schemas: dict[int, tuple[str, str]] = field(default_factory=dict)  # id -> (name, enc.)
    channels: dict[int, tuple[str, int, bytes]] = field(default_factory=dict)  # id -> topic,..
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)  # channel, time, data
    complete: bool = False      # the file ends with a footer (it was closed)
    stopped_at: int = 0         # the offset of the first record that was cut short, or the end
    size: int = 0
    why: str = ''               # why the scan stopped before the end


def _string(buf: io.BytesIO) -> str:
    (n,) = struct.unpack('<I', buf.read(4))
    return buf.read(n).decode('utf-8')


def _records(data: bytes, start: int, scan: Scan, top: bool) -> None:
    """
    Read the records of ``data`` from ``start`` into ``scan`` (chunks recursively once).

    At the top level, stop at the first record cut short.
    """
    pos = start
    while pos < len(data):
        if pos + 9 > len(data):
            scan.why = f'a record header cut short at byte {pos}'
            break
        op = data[pos]
        (length,) = struct.unpack_from('<Q', data, pos + 1)
        body_start, body_end = pos + 9, pos + 9 + length
        if body_end > len(data):
            scan.why = (f'a record (opcode 0x{op:02x}) of {length} bytes cut short at byte '
                        f'{pos}: the writer died while writing it')
            break
        body = data[body_start:body_end]
        try:
            _record(op, body, scan)
        except (struct.error, UnicodeDecodeError, ValueError) as exc:
            scan.why = f'an unreadable record (opcode 0x{op:02x}) at byte {pos}: {exc}'
            break
        pos = body_end
        if top and op == OP_FOOTER:
            scan.complete = True
            break
    if top:
        scan.stopped_at = pos


def _record(op: int, body: bytes, scan: Scan) -> None:
    buf = io.BytesIO(body)
    if op == OP_SCHEMA:
        (sid,) = struct.unpack('<H', buf.read(2))
        scan.schemas[sid] = (_string(buf), _string(buf))
    elif op == OP_CHANNEL:
        cid, sid = struct.unpack('<HH', buf.read(4))
        topic = _string(buf)
        _string(buf)                # the message encoding: cdr
        (n,) = struct.unpack('<I', buf.read(4))
        scan.channels[cid] = (topic, sid, buf.read(n))
    elif op == OP_MESSAGE:
        cid, _seq, log_time, _pub = struct.unpack('<HIQQ', buf.read(22))
        scan.messages.append((cid, log_time, body[22:]))
    elif op == OP_CHUNK:
        _start, _end, size, crc = struct.unpack('<QQQI', buf.read(28))
        compression = _string(buf)
        (n,) = struct.unpack('<Q', buf.read(8))
        records = buf.read(n)
        if len(records) != n:
            raise ValueError('chunk shorter than it says')
        records = _decompress(records, compression, size, crc)
        inner = Scan()
        _records(records, 0, inner, top=False)
        if inner.why:
            raise ValueError(f'inside a chunk: {inner.why}')
        scan.schemas.update(inner.schemas)
        scan.channels.update(inner.channels)
        scan.messages.extend(inner.messages)


def _decompress(data: bytes, compression: str, size: int, crc: int) -> bytes:
    """Return a chunk's records: rosbags' own decompression ('', lz4, zstd) and CRC check."""
    from rosbags.rosbag2.storage_mcap import decompress
    try:
        return decompress(data, compression, size, crc)
    except Exception as exc:       # rosbags raises its ReaderError, or the codec's own
        raise ValueError(f'a chunk that does not decompress ({exc})') from None


def scan_mcap(path: Path) -> Scan:
    """Every schema, channel and message of the complete records of the MCAP file ``path``."""
    data = Path(path).read_bytes()
    scan = Scan(size=len(data))
    if not data.startswith(MAGIC):
        raise RecoverError(f'{path}: not an MCAP file (no MCAP magic at its start)')
    _records(data, len(MAGIC), scan, top=True)
    return scan


def _qos(metadata: bytes) -> list:
    buf = io.BytesIO(metadata)
    while buf.tell() < len(metadata):
        key, value = _string(buf), _string(buf)
        if key == 'offered_qos_profiles':
            return parse_qos(value) if value.strip() else []
    return []


def bag_file(bag: Path) -> Path:
    """
    Return the one storage file of the bag folder ``bag``.

    It refuses what cannot be recovered.
    """
    if not bag.is_dir():
        raise RecoverError(f'{bag}: no such bag folder')
    if list(bag.glob('*.db3')):
        raise RecoverError(f'{bag}: a sqlite3 bag; the rosbags writer commits its messages '
                           'only at close, so a killed recorder left none to recover')
    files = sorted(bag.glob('*.mcap'))
    if len(files) != 1:
        raise RecoverError(f'{bag}: expected one .mcap file, found {len(files)}')
    return files[0]


def recover(bag: Path, out: Path) -> tuple[Scan, dict[str, int]]:
    """
    Write the messages of ``bag``'s MCAP file that survived into the new bag ``out``.

    Return the scan and the messages written per topic.
    """
    scan = scan_mcap(bag_file(bag))
    if out.exists():
        raise RecoverError(f'{out}: exists already; choose another --out')
    typestore = fmtej_typestore()
    writer = Writer(out, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
    counts: dict[str, int] = {}
    digests: dict[str, Digest] = {}
    try:
        writer.open()
        conns = {}
        for cid, (topic, sid, metadata) in sorted(scan.channels.items()):
            msgtype = scan.schemas.get(sid, ('?', ''))[0]
            if msgtype not in typestore.types:
                print(f'fmtej-bag-recover: {topic}: type {msgtype!r} is unknown here; its '
                      'messages are left out', file=sys.stderr)
                continue
            conns[cid] = writer.add_connection(topic, msgtype, typestore=typestore,
                                               offered_qos_profiles=_qos(metadata))
            counts[topic], digests[topic] = 0, Digest()
        for cid, stamp, data in scan.messages:
            conn = conns.get(cid)
            if conn is None:
                continue
            writer.write(conn, stamp, data)
            counts[conn.topic] += 1
            digests[conn.topic].add(data)
    except WriterError as exc:
        raise RecoverError(f'{out}: cannot write the new bag: {exc}') from None
    finally:
        writer.close()
    write_integrity(out, digests)
    return scan, counts


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='fmtej-bag-recover', description=__doc__.strip().split(
        '\n\n')[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('bag', type=Path, help='the bag folder a killed recorder left')
    parser.add_argument('--out', type=Path, default=None,
                        help='the new bag folder (default: BAG_recovered)')
    args = parser.parse_args(argv)
    out = args.out or args.bag.with_name(args.bag.name + '_recovered')
    if (args.bag / 'metadata.yaml').is_file():
        print(f'fmtej-bag-recover: note: {args.bag} has a metadata.yaml (it was closed); '
              'recovering its messages anyway', file=sys.stderr)
    try:
        scan, counts = recover(args.bag, out)
    except (RecoverError, OSError) as exc:
        print(f'fmtej-bag-recover: {exc}', file=sys.stderr)
        return 2
    total = sum(counts.values())
    print(f'{args.bag}: {scan.size} bytes, {"closed" if scan.complete else "not closed"}; '
          f'read up to byte {scan.stopped_at}' + (f' ({scan.why})' if scan.why else ''))
    print(f'recovered {total} messages into {out}: '
          + ', '.join(f'{t} {n}' for t, n in counts.items()))
    if not total:
        print('fmtej-bag-recover: no complete message was found (the recorder died before '
              'its first chunk was flushed)', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
