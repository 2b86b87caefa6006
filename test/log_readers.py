"""Reading an MCAP log with third-party readers only (rosbags, mcap + mcap_ros2), as a user would.

:func:`read_everywhere` decodes every message of a file with rosbags' own schema parser and
with mcap's seeking and non-seeking readers; a file that any of them refuses fails the test.
"""

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader


def rosbags_messages(path):
    """``[(topic, log time ns, decoded message)]`` of ``path`` read by rosbags (raises if it refuses)."""
    with AnyReader([path]) as reader:
        return [(c.topic, stamp, reader.deserialize(raw, c.msgtype)) for c, stamp, raw in reader.messages()]


def mcap_messages(path, seeking=True):
    """``[(topic, log time ns, decoded message)]`` of ``path`` read by mcap with mcap_ros2 decoding."""
    with open(path, "rb") as stream:
        if not seeking:   # a pipe-like stream: the reader cannot use the summary
            stream = _Unseekable(stream)
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        return [(channel.topic, message.log_time, decoded)
                for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False)]


def read_everywhere(path):
    """The topics of ``path`` in file order, after checking that rosbags and both mcap readers decode
    every message alike and that log times never decrease."""
    by_rosbags = rosbags_messages(path)
    by_mcap = mcap_messages(path)
    by_stream = mcap_messages(path, seeking=False)
    topics = [topic for topic, _, _ in by_mcap]
    times = [stamp for _, stamp, _ in by_mcap]
    assert times == sorted(times), f"{path}: log times decrease"
    assert [(t, s) for t, s, _ in by_rosbags] == [(t, s) for t, s, _ in by_mcap] == \
        [(t, s) for t, s, _ in by_stream], path
    return topics


class _Unseekable:
    def __init__(self, stream):
        self._stream = stream

    def read(self, size=-1):
        return self._stream.read(size)

    def seekable(self):
        return False
