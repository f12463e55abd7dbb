"""The recorder's integrity record and its check (fmtej_sim.bag_integrity, issue #15 item 5):
missing, extra and altered messages are each named; the order they are read in is not."""

import pytest

from fmtej_sim.bag_integrity import Digest, mismatches, read_integrity, write_integrity

MESSAGES = [b'\x00\x01\x00\x00abc', b'\x00\x01\x00\x00defg', b'\x00\x01\x00\x00h']


def digest(messages):
    d = Digest()
    for m in messages:
        d.add(m)
    return d


def test_a_bag_read_back_in_another_order_matches(tmp_path):
    write_integrity(tmp_path, {'/a': digest(MESSAGES)})
    recorded = read_integrity(tmp_path)
    assert mismatches(recorded, {'/a': digest(reversed(MESSAGES))}) == {}


@pytest.mark.parametrize('read, word', [
    (MESSAGES[:2], '2 of the 3 messages recorded are readable'),
    (MESSAGES + [b'x'], '4 of the 3'),
    ([MESSAGES[0], MESSAGES[1], b'\x00\x01\x00\x00i'], 'bytes differ')])
def test_missing_extra_and_altered_messages_are_named(tmp_path, read, word):
    write_integrity(tmp_path, {'/a': digest(MESSAGES), '/b': digest(MESSAGES)})
    found = mismatches(read_integrity(tmp_path), {'/a': digest(read), '/b': digest(MESSAGES)})
    assert list(found) == ['/a'] and found['/a'].startswith('/a: ') and word in found['/a']


def test_no_record_and_a_broken_record(tmp_path):
    assert read_integrity(tmp_path) is None           # ros2 bag record, or a killed recorder
    (tmp_path / 'fmtej_integrity.json').write_text('{"topics": {"/a": {"count": 1}}}')
    with pytest.raises(ValueError, match='not a readable integrity record'):
        read_integrity(tmp_path)
