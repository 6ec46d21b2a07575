"""Reads fowm episode files with the Python `mcap` package (an independent reader) and prints what
it found as JSON: per-topic message counts, schema names and encodings, the episode metadata, the
attachments, and checks on the payloads (protobuf decoded through the file's own descriptors,
JPEG magic, JSON that parses, log times in order per channel).

Usage: python check_episode.py seekable|stream FILE...
  seekable: the summary-driven reader; stream: NonSeekingReader in file order (for recovered files).
"""

import json
import sys

from mcap.decoder import DecoderFactory as BaseFactory
from mcap.reader import NonSeekingReader, SeekingReader
from mcap_protobuf.decoder import DecoderFactory


class JsonFactory(BaseFactory):
    """Decodes `json` channels."""

    def decoder_for(self, message_encoding, schema):
        return json.loads if message_encoding == "json" else None


def check(path, mode):
    out = {"path": path, "topics": {}, "schemas": {}, "metadata": [], "attachments": [], "problems": []}
    with open(path, "rb") as f:
        if mode == "stream":
            reader = NonSeekingReader(f, decoder_factories=[DecoderFactory(), JsonFactory()], record_size_limit=None)
            messages = reader.iter_decoded_messages(log_time_order=False)
        else:
            reader = SeekingReader(f, decoder_factories=[DecoderFactory(), JsonFactory()])
            messages = reader.iter_decoded_messages(log_time_order=False)
        last = {}
        for schema, channel, message, decoded in messages:
            t = channel.topic
            out["topics"][t] = out["topics"].get(t, 0) + 1
            out["schemas"][t] = [schema.name, schema.encoding, channel.message_encoding]
            if message.log_time < last.get(t, 0):
                out["problems"].append(f"{t}: log_time goes back")
            last[t] = message.log_time
            if schema.name == "foxglove.CompressedImage":
                if decoded.format != "jpeg" or not decoded.data.startswith(b"\xff\xd8"):
                    out["problems"].append(f"{t}: not a JPEG")
            elif schema.name == "foxglove.CameraCalibration":
                if len(decoded.K) != 9 or decoded.width == 0:
                    out["problems"].append(f"{t}: bad calibration")
            elif channel.message_encoding == "json" and "timestamp" not in decoded:
                out["problems"].append(f"{t}: JSON message without timestamp")
    with open(path, "rb") as f:
        reader = NonSeekingReader(f) if mode == "stream" else SeekingReader(f)
        for m in reader.iter_metadata():
            out["metadata"].append({"name": m.name, "meta": json.loads(m.metadata.get("meta_json", "null"))})
        if mode != "stream":
            for a in reader.iter_attachments():
                out["attachments"].append(a.name)
    return out


def main():
    mode, files = sys.argv[1], sys.argv[2:]
    print(json.dumps([check(p, mode) for p in files]))


if __name__ == "__main__":
    main()
