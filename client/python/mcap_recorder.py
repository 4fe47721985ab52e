"""Records a served scene into an MCAP file (mcap.dev/spec) that Foxglove, Lichtblick and Rerun
open, the Python twin of client/mcap/scene_recorder.h: the same topics, schemas and messages.

  /tf                    foxglove.FrameTransform     world -> ego, ego -> each camera
  /<camera>/image        foxglove.CompressedImage    the JPEG / PNG bytes as sent (base64)
  /<camera>/calibration  foxglove.CameraCalibration  K as sent, P = [K | 0]
  /detections            foxglove.SceneUpdate        per OK result: a cube, a 1 s velocity arrow
                                                     and forecast line strips per detection, the
                                                     ego box and its plan; the last update deleted

The file: magic, Header, Schemas and Channels as added, messages in uncompressed Chunks each
followed by its Message Index records, Data End, the summary (Schemas, Channels, Statistics, Chunk
Indexes), its Summary Offsets, Footer, magic; every CRC computed (zlib.crc32). Times are the
frames' timestamps in nanoseconds. Standard library only.
"""

import base64
import json
import math
import struct
import zlib

MAGIC = b"\x89MCAP0\r\n"
HEADER, FOOTER, SCHEMA, CHANNEL, MESSAGE, CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
MESSAGE_INDEX, CHUNK_INDEX, STATISTICS, SUMMARY_OFFSET, DATA_END = 0x07, 0x08, 0x0B, 0x0E, 0x0F


def _string(s):
    data = s.encode() if isinstance(s, str) else s
    return struct.pack("<I", len(data)) + data


def _record(opcode, content):
    return struct.pack("<BQ", opcode, len(content)) + content


class McapWriter:
    """Writes one MCAP file; one thread at a time. Ids are numbered from 1 in the order added."""

    def __init__(self, path, chunk_bytes=1 << 20, library="mambabev-python"):
        self._file = open(path, "wb")
        self._chunk_bytes = chunk_bytes
        self._offset = 0
        self._data_crc = 0
        self._in_data = True
        self._schemas, self._channels, self._chunk_indexes = [], [], []
        self._chunk, self._chunk_times, self._chunk_index = b"", None, {}
        self._count, self._times, self._per_channel, self._sequence = 0, None, {}, {}
        self._emit(MAGIC + _record(HEADER, _string("") + _string(library)))

    def _emit(self, data):
        self._file.write(data)
        self._offset += len(data)
        if self._in_data:
            self._data_crc = zlib.crc32(data, self._data_crc)

    def add_schema(self, name, encoding, data):
        schema_id = len(self._schemas) + 1
        self._schemas.append(_record(SCHEMA, struct.pack("<H", schema_id) + _string(name) +
                                     _string(encoding) + _string(data)))
        self._emit(self._schemas[-1])
        return schema_id

    def add_channel(self, topic, message_encoding, schema_id):
        channel_id = len(self._channels) + 1
        self._channels.append(_record(CHANNEL, struct.pack("<HH", channel_id, schema_id) +
                                      _string(topic) + _string(message_encoding) + _string(b"")))
        self._emit(self._channels[-1])
        return channel_id

    def write(self, channel_id, log_time_ns, data):
        sequence = self._sequence.get(channel_id, 0)
        self._sequence[channel_id] = sequence + 1
        self._chunk_index.setdefault(channel_id, []).append((log_time_ns, len(self._chunk)))
        self._chunk += _record(MESSAGE, struct.pack("<HIQQ", channel_id, sequence, log_time_ns,
                                                    log_time_ns) + data)
        lo, hi = self._chunk_times or (log_time_ns, log_time_ns)
        self._chunk_times = (min(lo, log_time_ns), max(hi, log_time_ns))
        lo, hi = self._times or (log_time_ns, log_time_ns)
        self._times = (min(lo, log_time_ns), max(hi, log_time_ns))
        self._count += 1
        self._per_channel[channel_id] = self._per_channel.get(channel_id, 0) + 1
        if len(self._chunk) >= self._chunk_bytes:
            self._flush_chunk()

    def _flush_chunk(self):
        if not self._chunk:
            return
        start, end = self._chunk_times
        size = len(self._chunk)
        chunk = _record(CHUNK, struct.pack("<QQQI", start, end, size, zlib.crc32(self._chunk)) +
                        _string("") + struct.pack("<Q", size) + self._chunk)
        chunk_offset = self._offset
        self._emit(chunk)
        indexes_start, offsets = self._offset, {}
        for channel_id, entries in sorted(self._chunk_index.items()):
            offsets[channel_id] = self._offset
            entries_bytes = b"".join(struct.pack("<QQ", t, o) for t, o in entries)
            self._emit(_record(MESSAGE_INDEX, struct.pack("<H", channel_id) +
                               _string(entries_bytes)))
        offsets_bytes = b"".join(struct.pack("<HQ", c, o) for c, o in sorted(offsets.items()))
        self._chunk_indexes.append(_record(
            CHUNK_INDEX, struct.pack("<QQQQ", start, end, chunk_offset, len(chunk)) +
            _string(offsets_bytes) + struct.pack("<Q", self._offset - indexes_start) +
            _string("") + struct.pack("<QQ", size, size)))
        self._chunk, self._chunk_times, self._chunk_index = b"", None, {}

    def close(self):
        self._flush_chunk()
        self._in_data = False
        self._emit(_record(DATA_END, struct.pack("<I", self._data_crc)))
        summary_start = self._offset
        summary, groups = b"", []
        start, end = self._times or (0, 0)
        counts = b"".join(struct.pack("<HQ", c, n) for c, n in sorted(self._per_channel.items()))
        statistics = _record(STATISTICS, struct.pack(
            "<QHIIIIQQ", self._count, len(self._schemas), len(self._channels), 0, 0,
            len(self._chunk_indexes), start, end) + _string(counts))
        for opcode, records in ((SCHEMA, self._schemas), (CHANNEL, self._channels),
                                (STATISTICS, [statistics]), (CHUNK_INDEX, self._chunk_indexes)):
            if records:
                group_start = summary_start + len(summary)
                summary += b"".join(records)
                groups.append((opcode, group_start, summary_start + len(summary) - group_start))
        summary_offset_start = summary_start + len(summary)
        for opcode, group_start, length in groups:
            summary += _record(SUMMARY_OFFSET, struct.pack("<BQQ", opcode, group_start, length))
        footer = struct.pack("<BQQQ", FOOTER, 20, summary_start, summary_offset_start)
        footer += struct.pack("<I", zlib.crc32(footer, zlib.crc32(summary)))
        self._emit(summary + footer + MAGIC)
        self._file.close()


def _time(timestamp_us):
    return {"sec": timestamp_us // 1_000_000, "nsec": (timestamp_us % 1_000_000) * 1000}


def _vector(x, y, z):
    return {"x": x, "y": y, "z": z}


def _pose(x, y, z, yaw):
    return {"position": _vector(x, y, z),
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}}


def _colour(label, alpha=0.8):
    hue = math.fmod(label * 0.61803398875, 1.0) * 6.0
    x = 1.0 - abs(math.fmod(hue, 2.0) - 1.0)
    r, g, b = [(1.0, x, 0.2), (x, 1.0, 0.2), (0.2, 1.0, x), (0.2, x, 1.0), (x, 0.2, 1.0),
               (1.0, 0.2, x)][min(int(hue), 5)]
    return {"r": r, "g": g, "b": b, "a": alpha}


def _line(points, colour, thickness):
    return {"type": 0, "pose": _pose(0, 0, 0, 0), "thickness": thickness,
            "scale_invariant": False, "points": points, "color": colour}


def _entity(timestamp_us, entity_id):
    return {"timestamp": _time(timestamp_us), "frame_id": "ego", "id": entity_id,
            "lifetime": _time(0), "frame_locked": False, "metadata": [], "cubes": [],
            "arrows": [], "lines": []}


# Foxglove's schema names; the schema texts describe the JSON written (viewers pick panels by name).
SCHEMAS = {
    "foxglove.FrameTransform": ["timestamp", "parent_frame_id", "child_frame_id", "translation",
                                "rotation"],
    "foxglove.CompressedImage": ["timestamp", "frame_id", "data", "format"],
    "foxglove.CameraCalibration": ["timestamp", "frame_id", "width", "height", "distortion_model",
                                   "D", "K", "R", "P"],
    "foxglove.SceneUpdate": ["deletions", "entities"],
}


class SceneRecorder:
    """A scene as served, into `path`: record_frame for each frame sent, record_result for each
    result; close at the end."""

    def __init__(self, path):
        self._writer = McapWriter(path)
        self._schemas, self._channels = {}, {}

    def _channel(self, topic, schema):
        if topic not in self._channels:
            if schema not in self._schemas:
                text = json.dumps({"title": schema, "type": "object",
                                   "properties": {k: {} for k in SCHEMAS[schema]}})
                self._schemas[schema] = self._writer.add_schema(schema, "jsonschema", text)
            self._channels[topic] = self._writer.add_channel(topic, "json", self._schemas[schema])
        return self._channels[topic]

    def _write(self, topic, schema, timestamp_us, message):
        self._writer.write(self._channel(topic, schema), timestamp_us * 1000,
                           json.dumps(message).encode())

    def record_frame(self, frame):
        t = frame.timestamp_us

        def transform(parent, child, pose):
            self._write("/tf", "foxglove.FrameTransform", t, {
                "timestamp": _time(t), "parent_frame_id": parent, "child_frame_id": child,
                "translation": _vector(pose.translation.x, pose.translation.y,
                                       pose.translation.z),
                "rotation": {"x": pose.rotation.x, "y": pose.rotation.y, "z": pose.rotation.z,
                             "w": pose.rotation.w}})

        transform("world", "ego", frame.ego_pose)
        for camera in frame.cameras:
            transform("ego", camera.name, camera.cam_to_ego)
            image_format = {1: "jpeg", 2: "png"}.get(camera.encoding)
            if image_format:
                self._write(f"/{camera.name}/image", "foxglove.CompressedImage", t, {
                    "timestamp": _time(t), "frame_id": camera.name,
                    "data": base64.b64encode(camera.data).decode(), "format": image_format})
            if len(camera.intrinsics) == 9:
                k = list(camera.intrinsics)
                self._write(f"/{camera.name}/calibration", "foxglove.CameraCalibration", t, {
                    "timestamp": _time(t), "frame_id": camera.name, "width": camera.width,
                    "height": camera.height, "distortion_model": "plumb_bob", "D": [0] * 5,
                    "K": k, "R": [1, 0, 0, 0, 1, 0, 0, 0, 1],
                    "P": [k[0], k[1], k[2], 0, k[3], k[4], k[5], 0, k[6], k[7], k[8], 0]})

    def record_result(self, result):
        if result.status.code != 0:
            return
        t = result.timestamp_us
        entities = []
        for i, d in enumerate(result.detections):
            b = d.ego_box
            e = _entity(t, f"detection-{i}")
            e["metadata"] = [{"key": "class", "value": d.class_name},
                             {"key": "score", "value": f"{d.score:.6f}"},
                             {"key": "attribute", "value": d.attribute}]
            e["cubes"].append({"pose": _pose(b.center.x, b.center.y, b.center.z, b.yaw),
                               "size": _vector(b.length, b.width, b.height),
                               "color": _colour(d.label)})
            speed = math.hypot(b.velocity.x, b.velocity.y)
            if speed > 0:
                e["arrows"].append({
                    "pose": _pose(b.center.x, b.center.y, b.center.z,
                                  math.atan2(b.velocity.y, b.velocity.x)),
                    "shaft_length": speed, "shaft_diameter": 0.1, "head_length": 0.3,
                    "head_diameter": 0.3, "color": _colour(d.label, 1.0)})
            for f in d.forecasts:
                points = [_vector(b.center.x, b.center.y, b.center.z)] + [
                    _vector(p.ego_position.x, p.ego_position.y, b.center.z) for p in f.points]
                e["lines"].append(_line(points, _colour(d.label, 1.0), 0.05 + 0.15 * f.probability))
            entities.append(e)
        ego = _entity(t, "ego")
        ego["cubes"].append({"pose": _pose(1.5, 0.0, 0.8, 0.0), "size": _vector(4.5, 1.9, 1.6),
                             "color": {"r": 1, "g": 1, "b": 1, "a": 0.5}})
        if result.HasField("plan"):
            points = [_vector(0, 0, 0)] + [_vector(p.ego_position.x, p.ego_position.y, 0.0)
                                           for p in result.plan.points]
            ego["lines"].append(_line(points, {"r": 0.1, "g": 1.0, "b": 0.1, "a": 1.0}, 0.3))
        entities.append(ego)
        self._write("/detections", "foxglove.SceneUpdate", t, {
            "deletions": [{"timestamp": _time(t), "type": 1, "id": ""}], "entities": entities})

    def close(self):
        self._writer.close()
