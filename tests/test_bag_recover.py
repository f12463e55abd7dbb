"""Recordings that survive (issue #15, item 5): a killed recorder's bag recovered, a full disk.

1. Pure: a bag of several MCAP chunks cut short as a killed writer leaves it (no summary, no
   footer, no metadata.yaml, maybe half a chunk): ``fmtej-bag-recover`` finds every message of
   the complete chunks and writes a bag that rosbags and fmtej-analyze's integrity check read.
2. Multi-process: the recorder node killed with SIGKILL while it records, then recovered.
3. A real full disk (root only: a 12 MB tmpfs in a private mount namespace): the recorder stops
   on its own before the disk is full, says so, exits with status 3, and leaves a closed,
   readable bag.
"""

import os
from pathlib import Path
import shutil
import signal
import subprocess
import time

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

from fmtej_sim import bag_recover
from fmtej_sim.bag_integrity import Digest, mismatches, read_integrity
from fmtej_sim.graph import executable, start_node, stop_process

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
PAYLOAD = 20_000        # bytes of image data per message: ~52 messages per 1 MiB chunk


def _image(seq):
    return T['sensor_msgs/msg/Image'](
        header=T['std_msgs/msg/Header'](
            stamp=T['builtin_interfaces/msg/Time'](sec=seq, nanosec=0), frame_id=str(seq)),
        height=1, width=PAYLOAD, encoding='mono8', is_bigendian=0, step=PAYLOAD,
        data=np.full(PAYLOAD, seq % 256, dtype='uint8'))


def _write_bag(path, n):
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection('/camera/image_raw', 'sensor_msgs/msg/Image',
                                     typestore=TS)
        for seq in range(n):
            writer.write(conn, seq * 1_000_000, TS.serialize_cdr(_image(seq),
                                                                 'sensor_msgs/msg/Image'))


def _read(bag):
    """The frame ids (ints) of the bag's images, in order."""
    with AnyReader([Path(bag)]) as reader:
        return [int(reader.deserialize(raw, conn.msgtype).header.frame_id)
                for conn, _, raw in reader.messages()]


def _chunk_ends(mcap):
    """Offsets where each chunk record (opcode 0x06) of the file ends."""
    data = mcap.read_bytes()
    pos, ends = len(bag_recover.MAGIC), []
    while pos + 9 <= len(data):
        length = int.from_bytes(data[pos + 1:pos + 9], 'little')
        if data[pos] == bag_recover.OP_CHUNK:
            ends.append(pos + 9 + length)
        pos += 9 + length
    return ends


def _killed_copy(bag, killed, cut):
    """The bag as a killed writer would leave it, in the folder ``killed``: the file up to
    ``cut``, no metadata."""
    killed.mkdir()
    mcap = next(bag.glob('*.mcap'))
    (killed / 'killed.mcap').write_bytes(mcap.read_bytes()[:cut])
    return killed


def test_a_bag_cut_inside_a_chunk_gives_back_every_message_of_the_complete_chunks(tmp_path):
    bag = tmp_path / 'bag'
    _write_bag(bag, 200)
    ends = _chunk_ends(next(bag.glob('*.mcap')))
    assert len(ends) >= 3, ends
    killed = _killed_copy(bag, tmp_path / 'killed', ends[1] + 5000)   # part of chunk 3
    with pytest.raises(Exception):      # what no reader here could open
        _read(killed)
    assert bag_recover.main([str(killed)]) == 0
    got = _read(tmp_path / 'killed_recovered')
    # A prefix of what was written, in order: exactly the messages of the first two chunks.
    first_two = len(bag_recover.scan_mcap(
        _killed_copy(bag, tmp_path / 'two', ends[1]) / 'killed.mcap').messages)
    assert got == list(range(first_two)) and 50 <= first_two < 200
    # Its integrity record matches what it holds: fmtej-analyze reads it as undamaged.
    digest = Digest()
    with AnyReader([tmp_path / 'killed_recovered']) as reader:
        for _, _, raw in reader.messages():
            digest.add(raw)
    recorded = read_integrity(tmp_path / 'killed_recovered')
    assert mismatches(recorded, {'/camera/image_raw': digest}) == {}
    assert recorded['/camera/image_raw']['count'] == first_two


def test_a_closed_bag_is_recovered_whole_and_the_old_folder_is_not_touched(tmp_path, capsys):
    bag = tmp_path / 'bag'
    _write_bag(bag, 120)
    before = sorted((p.name, p.stat().st_size) for p in bag.iterdir())
    assert bag_recover.main([str(bag), '--out', str(tmp_path / 'copy')]) == 0
    assert _read(tmp_path / 'copy') == list(range(120))
    assert sorted((p.name, p.stat().st_size) for p in bag.iterdir()) == before
    assert 'closed' in capsys.readouterr().out
    # A second run does not overwrite the first one's output.
    assert bag_recover.main([str(bag), '--out', str(tmp_path / 'copy')]) == 2


def test_nothing_to_recover_and_bad_input_say_so(tmp_path, capsys):
    bag = tmp_path / 'bag'
    _write_bag(bag, 10)                      # one chunk, written only at close
    killed = _killed_copy(bag, tmp_path / 'killed', 200)   # the header, part of chunk 1
    assert bag_recover.main([str(killed)]) == 1
    assert 'no complete message' in capsys.readouterr().err
    sqlite = tmp_path / 'sqlite'
    sqlite.mkdir()
    (sqlite / 'sqlite_0.db3').write_bytes(b'')
    assert bag_recover.main([str(sqlite)]) == 2
    assert 'commits its messages only at close' in capsys.readouterr().err
    assert bag_recover.main([str(tmp_path / 'none')]) == 2
    (tmp_path / 'junk').mkdir()
    (tmp_path / 'junk' / 'junk.mcap').write_bytes(b'not an mcap file')
    assert bag_recover.main([str(tmp_path / 'junk')]) == 2
    assert 'not an MCAP file' in capsys.readouterr().err


# --- 2. and 3.: the recorder node in its own process ----------------------------------------

class ImagePublisher:
    """An rclpy node in a private context publishing numbered images on camera/image_raw."""

    def __init__(self):
        import rclpy
        from rclpy.context import Context
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import Image
        self.rclpy, self.Image = rclpy, Image
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('fmtej_bag_recover_test', context=self.context)
        self.pub = self.node.create_publisher(Image, 'camera/image_raw',
                                              qos_profile_sensor_data)
        self.sent = 0

    def wait_for_recorder(self, proc, timeout=30.0):
        end = time.monotonic() + timeout
        while self.pub.get_subscription_count() < 1:
            assert proc.poll() is None, f'the recorder died:\n{stop_process(proc)}'
            assert time.monotonic() < end, 'the recorder never subscribed'
            time.sleep(0.05)

    def publish(self, seconds, rate=200.0, until=None):
        end = time.monotonic() + seconds
        while time.monotonic() < end and not (until and until()):
            msg = self.Image(height=1, width=PAYLOAD, encoding='mono8', step=PAYLOAD,
                             data=bytes([self.sent % 256]) * PAYLOAD)
            msg.header.frame_id = str(self.sent)
            self.pub.publish(msg)
            self.sent += 1
            time.sleep(1.0 / rate)

    def close(self):
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


def test_a_recorder_killed_while_recording_leaves_a_bag_that_is_recovered(tmp_path):
    pytest.importorskip('rclpy')
    bag = tmp_path / 'bag'
    recorder = start_node('fmtej_sim', 'recorder_node', [
        '-p', f'bag_path:={bag}', '-p', 'topics:=[camera/image_raw]'])
    images = ImagePublisher()
    try:
        images.wait_for_recorder(recorder)
        images.publish(2.0)       # ~400 images, ~8 MB: several chunks flushed
        recorder.send_signal(signal.SIGKILL)
        recorder.wait(timeout=10.0)
    finally:
        images.close()
        stop_process(recorder)
    assert not (bag / 'metadata.yaml').exists()
    result = subprocess.run([executable('fmtej_sim', 'fmtej-bag-recover'), str(bag)],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr
    got = _read(tmp_path / 'bag_recovered')
    print(f'{images.sent} images published, {len(got)} recovered; {result.stdout.strip()}')
    # A prefix of the run, in order (best effort may drop some, never reorder or repeat).
    assert len(got) >= 52 and got == sorted(set(got)) and got[-1] < images.sent


@pytest.mark.skipif(os.geteuid() != 0 or shutil.which('unshare') is None,
                    reason='a real full disk needs a tmpfs in a private mount namespace (root)')
def test_a_full_disk_stops_the_recorder_with_a_closed_readable_bag(tmp_path):
    pytest.importorskip('rclpy')
    disk, out = tmp_path / 'disk', tmp_path / 'out'
    disk.mkdir()
    out.mkdir()
    # The recorder on a 12 MB tmpfs, seen only by its mount namespace; the bag is copied out
    # when it has exited.
    script = ('mount -t tmpfs -o size=12m fmtej_full "$0" || exit 97; "$@"; rc=$?; '
              'cp -a "$0/bag" "$FMTEJ_OUT/"; exit $rc')
    env = dict(os.environ, FMTEJ_OUT=str(out))
    recorder = start_node('fmtej_sim', 'recorder_node', [
        '-p', f'bag_path:={disk / "bag"}', '-p', 'topics:=[camera/image_raw]',
        '-p', 'min_free_mb:=4'], env=env, prefix=('unshare', '-m', 'bash', '-c', script,
                                                  str(disk)))
    images = ImagePublisher()
    try:
        images.wait_for_recorder(recorder)
        images.publish(30.0, until=lambda: recorder.poll() is not None)
        recorder.wait(timeout=30.0)
    finally:
        images.close()
        log = stop_process(recorder)
    assert recorder.returncode == 3, log
    assert 'the disk is almost full' in log and 'recording stopped' in log, log
    got = _read(out / 'bag')         # metadata.yaml and an index: a closed bag
    print(f'{images.sent} images published, {len(got)} in the bag; {log.strip()[-300:]}')
    # 12 MB less the 4 MB kept free, in ~20 kB images.
    assert 200 <= len(got) <= 12_000_000 // PAYLOAD and got == sorted(set(got))
    digest = Digest()
    with AnyReader([out / 'bag']) as reader:
        for _, _, raw in reader.messages():
            digest.add(raw)
    assert mismatches(read_integrity(out / 'bag'), {'/camera/image_raw': digest}) == {}
