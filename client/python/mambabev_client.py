#!/usr/bin/python3
"""Python client of the MambaBEV service (proto/mambabev/v1/mambabev.proto).

An importable module and a command line tool. The Python stubs are generated from the .proto at
run time (grpc_tools.protoc into a temporary directory), so nothing generated is kept in the tree.

    /usr/bin/python3 client/python/mambabev_client.py --server=127.0.0.1:50051 --frames=5

streams a synthetic scene of 5 frames over StreamScene and prints one line per result.

Metadata: every call that names a session sends it as `x-session-id` (a load balancer hashing on
it keeps the session on one replica); `authorization: Bearer <token>` when a token is given and
`x-mambabev-tenant` when a tenant is given (servers without tokens).

Error policy of a scene stream (the C++ client's, client/mambabev_client.h):
- A per-frame error arrives as a FrameResult whose `status` is not OK; the stream goes on.
- FAILED_PRECONDITION (the server does not know the session: evicted, or this client was moved
  to another replica): the refused frame is not resent; the next frame sent carries
  `start_of_scene`, which restarts the scene on the serving replica.
- RESOURCE_EXHAUSTED (overloaded, nothing changed): the client stops sending new frames, lets the
  frames in flight finish, waits the server's `retry_delay_ms` (or its own backoff), then resends
  the refused frames, at most `max_attempts` sends per frame. A refused frame older than a frame the
  server has since admitted can no longer be sent in order; its refusal is then its final result.
- A per-frame UNAVAILABLE (the replica is draining, or its worker failed): the frame never ran.
  Nothing more is sent on that stream; once its frames in flight are answered it is treated as a
  broken stream (below) and the frame is resent on a new one.
- A broken stream (UNAVAILABLE; UNKNOWN / INTERNAL "Stream removed", "RST_STREAM", "No status
  received", which is how a proxy reports a dead replica): the frames without a result are
  resent on a new stream after a backoff, at most `max_stream_attempts` streams in a row without
  an OK result. The first resent frame goes alone; if the new replica does not know the session
  (FAILED_PRECONDITION) it is resent once with `start_of_scene`. A resent frame the replica had
  already run is answered OUT_OF_RANGE: its final result.
- A stream ended as a whole with RESOURCE_EXHAUSTED is one of two things, told apart by the
  `retry-delay-ms` trailing metadata:
  - with it, the server's stream limit (--max_concurrent_streams) refused the stream (nothing
    changed): the stream is reopened after that delay (at least the client's own backoff), at most
    `max_attempts` streams in all, and its unanswered frames are sent again;
  - without it, gRPC ended the call because a frame was larger than the server's
    --max_message_bytes (or this client's max_message_bytes): the frame will never fit, so nothing
    is resent and stream_scene raises MessageTooLargeError (a grpc.RpcError) naming the limit and
    the largest unanswered frame.
"""

import argparse
import atexit
import importlib
import math
import os
import queue
import random
import shutil
import sys
import tempfile
import time
import uuid
from collections import deque
from io import BytesIO

import grpc
import numpy as np

import mcap_recorder

_HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_PROTO_DIR = os.path.normpath(os.path.join(_HERE, "..", "..", "proto"))
_PROTO_FILE = "mambabev/v1/mambabev.proto"

# Codes of per-frame results whose frame the server did not admit (the session is unchanged and
# the frame's timestamp does not count as sent).
_NOT_ADMITTED = (
    grpc.StatusCode.INVALID_ARGUMENT.value[0],
    grpc.StatusCode.FAILED_PRECONDITION.value[0],
    grpc.StatusCode.OUT_OF_RANGE.value[0],
    grpc.StatusCode.RESOURCE_EXHAUSTED.value[0],
)
_CODE_NAMES = {code.value[0]: code.name for code in grpc.StatusCode}

_SPEED_MPS = 5.0
_CAMERA_HEIGHT_M = 1.5
# Yaw of the i-th camera in nuScenes order (front, front-right, front-left, back, back-left,
# back-right), degrees; further cameras continue around the circle.
_CAMERA_YAWS_DEG = (0.0, -55.0, 55.0, 180.0, 110.0, -110.0)

_stubs = None


def code_name(code):
    """The gRPC status code name of an integer code (e.g. 3 -> "INVALID_ARGUMENT")."""
    return _CODE_NAMES.get(code, str(code))


def load_stubs(proto_dir=None, out_dir=None):
    """Generates and imports the Python stubs of the service; returns (pb2, pb2_grpc).

    proto_dir: the folder holding mambabev/v1/mambabev.proto (default: $MAMBABEV_PROTO_DIR, else
    the repository's proto/). out_dir: where the code is written (default: a temporary directory
    removed at exit). Generated once per process.
    """
    global _stubs
    if _stubs is not None:
        return _stubs
    from grpc_tools import protoc

    proto_dir = proto_dir or os.environ.get("MAMBABEV_PROTO_DIR") or DEFAULT_PROTO_DIR
    if not os.path.isfile(os.path.join(proto_dir, _PROTO_FILE)):
        raise FileNotFoundError(f"{_PROTO_FILE} not found under {proto_dir}")
    if out_dir is None:
        out_dir = tempfile.mkdtemp(prefix="mambabev_py_")
        atexit.register(shutil.rmtree, out_dir, True)
    os.makedirs(out_dir, exist_ok=True)
    rc = protoc.main(["grpc_tools.protoc", f"-I{proto_dir}", f"--python_out={out_dir}",
                      f"--grpc_python_out={out_dir}", os.path.join(proto_dir, _PROTO_FILE)])
    if rc != 0:
        raise RuntimeError(f"grpc_tools.protoc failed on {_PROTO_FILE} (exit status {rc})")
    sys.path.insert(0, out_dir)
    importlib.invalidate_caches()
    pb2 = importlib.import_module("mambabev.v1.mambabev_pb2")
    pb2_grpc = importlib.import_module("mambabev.v1.mambabev_pb2_grpc")
    _stubs = (pb2, pb2_grpc)
    return _stubs


# ---- Synthetic frames ------------------------------------------------------------------------

def _multiply(a, b):
    """Hamilton product a * b of (w, x, y, z) quaternions."""
    return (a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
            a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
            a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
            a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0])


def _camera_rotation(index):
    """camera (x right, y down, z forward) -> ego (x forward, y left, z up) at the camera's yaw."""
    forward = (0.5, -0.5, 0.5, -0.5)
    yaw_deg = _CAMERA_YAWS_DEG[index] if index < len(_CAMERA_YAWS_DEG) else 360.0 * index / 7.0
    half_yaw = math.radians(yaw_deg) / 2.0
    return _multiply((math.cos(half_yaw), 0.0, 0.0, math.sin(half_yaw)), forward)


def texture(width, height, seed=0):
    """A deterministic height x width x 3 uint8 RGB image (the C++ synthetic frame's texture)."""
    x = np.arange(width, dtype=np.int64)[None, :]
    y = np.arange(height, dtype=np.int64)[:, None]
    rgb = np.empty((height, width, 3), dtype=np.uint8)
    rgb[..., 0] = (x * 7 + seed * 13) & 0xFF
    rgb[..., 1] = (y * 5 + seed * 29) & 0xFF
    rgb[..., 2] = ((x ^ y) + seed) & 0xFF
    return rgb


def encode_image(rgb, encoding):
    """(ImageEncoding value, bytes) of an RGB image; encoding is "jpeg", "png" or "raw"."""
    pb2, _ = load_stubs()
    if encoding == "raw":
        return pb2.IMAGE_ENCODING_RAW_RGB8, rgb.tobytes()
    from PIL import Image

    buffer = BytesIO()
    if encoding == "jpeg":
        Image.fromarray(rgb, "RGB").save(buffer, format="JPEG", quality=90)
        return pb2.IMAGE_ENCODING_JPEG, buffer.getvalue()
    if encoding == "png":
        Image.fromarray(rgb, "RGB").save(buffer, format="PNG")
        return pb2.IMAGE_ENCODING_PNG, buffer.getvalue()
    raise ValueError(f"unknown image encoding {encoding!r} (jpeg, png or raw)")


def synthetic_frame(model, session_id, timestamp_us, start_of_scene=False, seed=0,
                    encoding="jpeg"):
    """A well-formed Frame built from the server's ModelInfo alone (as client/synthetic_frame.h):
    every camera of the model at the model's content size with a deterministic texture, pinhole
    intrinsics (focal length = width / 2), cameras 1.5 m above the ego origin at nuScenes-like
    yaws, and an ego driving along global x at 5 m/s (position from the timestamp)."""
    pb2, _ = load_stubs()
    frame = pb2.Frame(session_id=session_id, timestamp_us=timestamp_us,
                      start_of_scene=start_of_scene,
                      command=pb2.DRIVING_COMMAND_GO_STRAIGHT)
    frame.ego_pose.translation.x = _SPEED_MPS * timestamp_us * 1e-6
    frame.ego_pose.rotation.w = 1.0
    frame.can.velocity_mps.x = _SPEED_MPS
    width, height = model.content_width, model.content_height
    image_encoding, data = encode_image(texture(width, height, seed), encoding)
    focal = width / 2.0
    for index, name in enumerate(model.camera_names):
        camera = frame.cameras.add(name=name, encoding=image_encoding, data=data, width=width,
                                   height=height)
        camera.intrinsics.extend([focal, 0.0, width / 2.0, 0.0, focal, height / 2.0, 0.0, 0.0,
                                  1.0])
        w, x, y, z = _camera_rotation(index)
        camera.cam_to_ego.rotation.w = w
        camera.cam_to_ego.rotation.x = x
        camera.cam_to_ego.rotation.y = y
        camera.cam_to_ego.rotation.z = z
        camera.cam_to_ego.translation.z = _CAMERA_HEIGHT_M
    return frame


def synthetic_scene(model, session_id, frames, interval_us=500_000, start_timestamp_us=0,
                    encoding="jpeg"):
    """`frames` synthetic frames of one scene, the first with start_of_scene."""
    return [synthetic_frame(model, session_id, start_timestamp_us + i * interval_us,
                            start_of_scene=(i == 0), seed=i, encoding=encoding)
            for i in range(frames)]


# ---- Health (grpc.health.v1 without its generated stubs) --------------------------------------

_HEALTH_SERVING = 1


def _health_status(response):
    """The `status` field (number 1, an enum) of a serialized HealthCheckResponse; 0 if absent."""
    pos = 0
    while pos < len(response):
        key, pos = _read_varint(response, pos)
        field, wire_type = key >> 3, key & 7
        if wire_type == 0:
            value, pos = _read_varint(response, pos)
            if field == 1:
                return value
        elif wire_type == 2:
            length, pos = _read_varint(response, pos)
            pos += length
        elif wire_type == 1:
            pos += 8
        elif wire_type == 5:
            pos += 4
        else:
            raise ValueError(f"malformed HealthCheckResponse (wire type {wire_type})")
    return 0


def _varint(value):
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if not value:
            out.append(byte)
            return bytes(out)
        out.append(byte | 0x80)


def _read_varint(data, pos):
    value, shift = 0, 0
    while True:
        if pos >= len(data):
            raise ValueError("malformed HealthCheckResponse (truncated varint)")
        byte = data[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if not byte & 0x80:
            return value, pos


# ---- The client -------------------------------------------------------------------------------

class SceneResult:
    """The final outcome of one frame of a scene: `number` is its position in the list given to
    stream_scene, `result` the server's FrameResult (status OK or the per-frame error), `sends`
    how many times the frame was sent."""

    def __init__(self, number, result, sends):
        self.number = number
        self.result = result
        self.sends = sends

    @property
    def code(self):
        return self.result.status.code

    @property
    def ok(self):
        return self.result.status.code == 0

    def line(self):
        """One human-readable line: frame index, detections, top score, batch size."""
        r = self.result
        if not self.ok:
            return (f"frame {self.number}: {code_name(r.status.code)}: {r.status.message}"
                    f" (sent {self.sends}x)")
        top = max((d.score for d in r.detections), default=0.0)
        return (f"frame {self.number}: frame_index={r.frame_index} detections={len(r.detections)}"
                f" top_score={top:.3f} batch_size={r.batch_size}"
                f" used_history={str(r.used_history).lower()}"
                f" total_ms={r.timings.total_us / 1000.0:.1f} server_id={r.server_id}")


class MessageTooLargeError(grpc.RpcError):
    """A StreamScene call ended RESOURCE_EXHAUSTED without the server's `retry-delay-ms` hint:
    gRPC refused a frame over a size limit (the server's --max_message_bytes, or this client's
    max_message_bytes). Not retryable: the same frame will never fit. code() and details() answer
    as a grpc.RpcError's; `cause` is gRPC's own error; `frame_number` and `frame_bytes` name the
    largest frame that had no result (None when none was in flight)."""

    def __init__(self, cause, max_message_bytes, frame_number=None, frame_bytes=None):
        super().__init__()
        self.cause = cause
        self.max_message_bytes = max_message_bytes
        self.frame_number = frame_number
        self.frame_bytes = frame_bytes
        frame = "" if frame_number is None else (
            f"; frame {frame_number} is {frame_bytes} bytes")
        self._details = (
            "message larger than a gRPC size limit: a frame over the server's "
            f"--max_message_bytes, or a message over this client's max_message_bytes "
            f"({max_message_bytes} bytes){frame}; not retried: the same frame will never fit "
            f"(send smaller or fewer images, or raise the limit). gRPC: {cause.details()}")

    def code(self):
        return grpc.StatusCode.RESOURCE_EXHAUSTED

    def details(self):
        return self._details

    def trailing_metadata(self):
        return self.cause.trailing_metadata()

    def __str__(self):
        return f"RESOURCE_EXHAUSTED: {self._details}"


class MambaBevClient:
    """A channel to one server and the service's calls. Raises grpc.RpcError on a failed call."""

    def __init__(self, target, ca_file=None, token=None, tenant=None, timeout_s=30.0,
                 max_message_bytes=64 << 20, proto_dir=None):
        pb2, pb2_grpc = load_stubs(proto_dir)
        self.pb2 = pb2
        self.target = target
        self.token = token
        self.tenant = tenant
        self.timeout_s = timeout_s
        self.max_message_bytes = max_message_bytes
        options = [("grpc.max_send_message_length", max_message_bytes),
                   ("grpc.max_receive_message_length", max_message_bytes)]
        if ca_file:
            with open(ca_file, "rb") as f:
                credentials = grpc.ssl_channel_credentials(root_certificates=f.read())
            self.channel = grpc.secure_channel(target, credentials, options=options)
        else:
            self.channel = grpc.insecure_channel(target, options=options)
        self.stub = pb2_grpc.MambaBEVStub(self.channel)
        self._health = self.channel.unary_unary("/grpc.health.v1.Health/Check")

    def close(self):
        self.channel.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def metadata(self, session_id=""):
        """The call metadata described in the module comment."""
        md = []
        if session_id:
            md.append(("x-session-id", session_id))
        if self.token:
            md.append(("authorization", f"Bearer {self.token}"))
        if self.tenant:
            md.append(("x-mambabev-tenant", self.tenant))
        return md

    # Unary calls.
    def get_model_info(self):
        return self.stub.GetModelInfo(self.pb2.GetModelInfoRequest(), metadata=self.metadata(),
                                      timeout=self.timeout_s)

    def detect(self, frame, session_id=None):
        session_id = session_id or frame.session_id
        return self.stub.Detect(frame, metadata=self.metadata(session_id), timeout=self.timeout_s)

    def get_latest(self, session_id):
        return self.stub.GetLatest(self.pb2.GetLatestRequest(session_id=session_id),
                                   metadata=self.metadata(session_id), timeout=self.timeout_s)

    def end_session(self, session_id):
        return self.stub.EndSession(self.pb2.EndSessionRequest(session_id=session_id),
                                    metadata=self.metadata(session_id),
                                    timeout=self.timeout_s).session

    def describe_session(self, session_id):
        return self.stub.DescribeSession(self.pb2.DescribeSessionRequest(session_id=session_id),
                                         metadata=self.metadata(session_id),
                                         timeout=self.timeout_s)

    def list_sessions(self):
        return self.stub.ListSessions(self.pb2.ListSessionsRequest(), metadata=self.metadata(),
                                      timeout=self.timeout_s).sessions

    def check_health(self, service=""):
        """grpc.health.v1.Health/Check: True for SERVING, False for the other states."""
        name = service.encode()
        request = (b"\x0a" + _varint(len(name)) + name) if name else b""  # field 1, a string
        response = self._health(request, metadata=self.metadata(), timeout=self.timeout_s)
        return _health_status(response) == _HEALTH_SERVING

    def wait_until_serving(self, timeout_s=60.0):
        """Polls the health service until SERVING; raises TimeoutError after timeout_s."""
        deadline = time.monotonic() + timeout_s
        last = "no answer"
        while time.monotonic() < deadline:
            try:
                if self.check_health():
                    return
                last = "NOT_SERVING"
            except grpc.RpcError as e:
                last = f"{e.code().name}: {e.details()}"
            time.sleep(0.1)
        raise TimeoutError(f"{self.target} not SERVING after {timeout_s} s ({last})")

    # Scene streams.
    def stream_scene(self, session_id, frames, window=4, max_attempts=4, initial_backoff_ms=50,
                     max_backoff_ms=2000, stream_timeout_s=3600.0, max_stream_attempts=8,
                     stream_initial_backoff_ms=100):
        """Streams `frames` (a list of Frame) as one scene over StreamScene, following the error
        policy of the module comment; yields a SceneResult per frame, in frame order.

        Every frame's session_id is set to `session_id`. At most `window` frames are sent and
        unanswered; the next is sent once a result arrives. The default is the server's
        --max_frames_in_flight_per_stream default: the server reads no more of a stream, so
        further frames would only wait in its transport (back-pressure, not an error).
        A broken stream (see the module comment) is reopened, at most `max_stream_attempts`
        streams in a row without an OK result, waiting stream_initial_backoff_ms doubling up to
        max_backoff_ms. Other stream-level failures raise grpc.RpcError; a frame over a message
        size limit raises MessageTooLargeError (not retried).
        """
        if window < 1 or max_attempts < 1:
            raise ValueError("window and max_attempts must be positive")
        todo = deque((number, frame, 0) for number, frame in enumerate(frames))
        restart = False
        stream_sends = 0
        breaks = 0  # broken streams in a row without an OK result
        probing = False  # after a break: one frame in flight until the replica answers it
        while todo:
            stream_sends += 1
            answered_ok = False
            requests = queue.Queue()
            call = self.stub.StreamScene(iter(requests.get, None),
                                         metadata=self.metadata(session_id),
                                         timeout=stream_timeout_s)
            in_flight = deque()
            retry_delay_ms = None  # set while sending is paused after a RESOURCE_EXHAUSTED
            half_closed = False
            draining = False  # a frame was answered UNAVAILABLE: send no more on this stream

            def send_more():
                nonlocal restart, half_closed
                while (len(in_flight) < (1 if probing else window) and todo
                       and retry_delay_ms is None and not draining):
                    number, frame, sends = todo.popleft()
                    frame.session_id = session_id
                    if restart:
                        frame.start_of_scene = True
                        restart = False
                    requests.put(frame)
                    in_flight.append((number, frame, sends + 1))
                if not in_flight and (not todo or draining) and not half_closed:
                    requests.put(None)
                    half_closed = True

            try:
                send_more()
                for result in call:
                    number, frame, sends = in_flight.popleft()
                    code = result.status.code
                    answered_ok = answered_ok or code == 0
                    if probing and code == grpc.StatusCode.FAILED_PRECONDITION.value[0]:
                        # The stream now reaches a replica that does not know the session: the
                        # frame never ran; resend it once, restarting the scene.
                        probing = False
                        restart = True
                        todo.appendleft((number, frame, sends))
                    elif (code == grpc.StatusCode.UNAVAILABLE.value[0]
                          and breaks + 1 < max_stream_attempts):
                        # The frame never ran (the replica drains): resend it on a new stream.
                        draining = True
                        todo = deque(sorted(list(todo) + [(number, frame, sends)],
                                            key=lambda item: item[0]))
                    elif code == grpc.StatusCode.RESOURCE_EXHAUSTED.value[0] and sends < max_attempts:
                        hint = result.status.retry_delay_ms or min(
                            initial_backoff_ms * 2 ** (sends - 1), max_backoff_ms)
                        retry_delay_ms = max(retry_delay_ms or 0, hint)
                        todo.appendleft((number, frame, sends))
                        # Keep the refused frames in frame order ahead of the unsent ones.
                        todo = deque(sorted(todo, key=lambda item: item[0]))
                    else:
                        probing = False
                        if code not in _NOT_ADMITTED:
                            # Refused frames older than this admitted one can no longer be sent
                            # in order: their refusal is final.
                            while (todo and todo[0][2] > 0
                                   and todo[0][1].timestamp_us < frame.timestamp_us):
                                old_number, old_frame, old_sends = todo.popleft()
                                yield SceneResult(old_number, self._refusal(old_frame), old_sends)
                        if code == grpc.StatusCode.FAILED_PRECONDITION.value[0]:
                            restart = True
                        yield SceneResult(number, result, sends)
                    if retry_delay_ms is not None and not in_flight:
                        time.sleep(retry_delay_ms / 1000.0)
                        retry_delay_ms = None
                    send_more()
                if draining:
                    # The stream ended after its frames in flight: reopen as after a break.
                    breaks = 0 if answered_ok else breaks + 1
                    probing = True
                    _sleep_backoff(stream_initial_backoff_ms, breaks, max_backoff_ms)
            except grpc.RpcError as e:
                if _is_broken_stream(e):
                    breaks = 0 if answered_ok else breaks + 1
                    if breaks >= max_stream_attempts:
                        raise
                    # The frames in flight have no result: resend them on a new stream, the
                    # first alone (probing) to learn whether the replica still knows the session.
                    todo = deque(sorted(list(todo) + list(in_flight), key=lambda item: item[0]))
                    probing = True
                    _sleep_backoff(stream_initial_backoff_ms, breaks, max_backoff_ms)
                    continue
                if e.code() != grpc.StatusCode.RESOURCE_EXHAUSTED:
                    raise
                hint_ms = _retry_delay_hint_ms(e)
                if hint_ms is None:
                    # No hint: gRPC refused a message over a size limit. Resending cannot help.
                    largest = max(in_flight, key=lambda item: item[1].ByteSize(), default=None)
                    raise MessageTooLargeError(
                        e, self.max_message_bytes,
                        None if largest is None else largest[0],
                        None if largest is None else largest[1].ByteSize()) from e
                if stream_sends >= max_attempts:
                    raise
                # The server's stream limit refused the stream (nothing changed): send its
                # unanswered frames again after the hint.
                todo = deque(sorted(list(todo) + [(n, f, s - 1) for n, f, s in in_flight],
                                    key=lambda item: item[0]))
                backoff_ms = min(initial_backoff_ms * 2 ** (stream_sends - 1), max_backoff_ms)
                time.sleep(max(hint_ms, backoff_ms) / 1000.0)
            finally:
                if not half_closed:
                    requests.put(None)
                call.cancel()

    def _refusal(self, frame):
        """The last RESOURCE_EXHAUSTED answer of a frame that is not resent."""
        return self.pb2.FrameResult(
            session_id=frame.session_id, timestamp_us=frame.timestamp_us,
            status=self.pb2.Status(code=grpc.StatusCode.RESOURCE_EXHAUSTED.value[0],
                                   message="refused (server overloaded); a later frame was "
                                           "admitted before it could be resent"))


def _sleep_backoff(initial_ms, breaks, max_ms):
    """Waits before stream `breaks` in a row is reopened: initial_ms doubling, at most max_ms,
    with 20% jitter so that the sessions of one dead replica do not all come back at once."""
    backoff_ms = min(initial_ms * 2 ** max(breaks - 1, 0), max_ms)
    time.sleep(backoff_ms * random.uniform(0.8, 1.2) / 1000.0)


def _is_broken_stream(error):
    """Whether a stream that failed with `error` broke on the way (the replica died, a proxy
    reset the stream or ended it without the server's status, the server drained): UNAVAILABLE,
    CANCELLED (this client cancels only after the stream ended), and UNKNOWN / INTERNAL with
    gRPC's messages for a reset or status-less HTTP/2 stream."""
    code = error.code()
    if code in (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.CANCELLED):
        return True
    if code in (grpc.StatusCode.UNKNOWN, grpc.StatusCode.INTERNAL):
        details = error.details() or ""
        return any(m in details for m in ("Stream removed", "RST_STREAM", "No status received"))
    return False


def _retry_delay_hint_ms(error):
    """The server's `retry-delay-ms` trailing metadata of a failed call (ms), or None."""
    for key, value in error.trailing_metadata() or ():
        if key == "retry-delay-ms":
            try:
                return max(int(value), 0)
            except ValueError:
                return None
    return None


# ---- Command line -----------------------------------------------------------------------------

def main(argv=None):
    parser = argparse.ArgumentParser(
        description="Streams a synthetic scene to a MambaBEV server and prints one line per "
                    "frame result.")
    parser.add_argument("--server", default="127.0.0.1:50051", help="HOST:PORT")
    parser.add_argument("--session", default="", help="session id (default: a random one)")
    parser.add_argument("--frames", type=int, default=5, help="frames in the scene")
    parser.add_argument("--interval_ms", type=int, default=500, help="time between frames")
    parser.add_argument("--encoding", choices=("jpeg", "png", "raw"), default="jpeg")
    parser.add_argument("--ca_file", default="",
                        help="TLS: CA bundle (PEM) that signed the server's certificate")
    parser.add_argument("--token", default="", help="bearer token (authorization metadata)")
    parser.add_argument("--tenant", default="",
                        help="x-mambabev-tenant metadata, for servers without tokens")
    parser.add_argument("--window", type=int, default=4,
                        help="frames sent and unanswered at most (the server's default limit)")
    parser.add_argument("--attempts", type=int, default=4,
                        help="sends per frame on RESOURCE_EXHAUSTED")
    parser.add_argument("--end", action="store_true", help="end the session afterwards")
    parser.add_argument("--mcap", default="",
                        help="also record the scene as served into this MCAP file "
                             "(mcap_recorder.py: Foxglove, Lichtblick, Rerun)")
    parser.add_argument("--proto_dir", default="", help="folder holding mambabev/v1/*.proto")
    args = parser.parse_args(argv)

    session = args.session or f"py-{uuid.uuid4().hex[:12]}"
    try:
        client = MambaBevClient(args.server, ca_file=args.ca_file or None,
                                token=args.token or None, tenant=args.tenant or None,
                                proto_dir=args.proto_dir or None)
    except (OSError, RuntimeError) as e:
        print(f"mambabev_client: {e}", file=sys.stderr)
        return 2
    try:
        model = client.get_model_info()
        print(f"model {model.preset}: {model.num_cameras} cameras, content "
              f"{model.content_width}x{model.content_height}, weights {model.weights_id}; "
              f"session {session}", file=sys.stderr)
        frames = synthetic_scene(model, session, args.frames, args.interval_ms * 1000,
                                 encoding=args.encoding)
        failed = 0
        recorder = mcap_recorder.SceneRecorder(args.mcap) if args.mcap else None
        if recorder:
            for frame in frames:
                recorder.record_frame(frame)
        for outcome in client.stream_scene(session, frames, window=args.window,
                                           max_attempts=args.attempts):
            print(outcome.line(), flush=True)
            failed += not outcome.ok
            if recorder:
                recorder.record_result(outcome.result)
        if recorder:
            recorder.close()
        if args.end:
            info = client.end_session(session)
            print(f"ended session {session}: frames_processed={info.frames_processed}",
                  file=sys.stderr)
        return 1 if failed else 0
    except grpc.RpcError as e:
        print(f"mambabev_client: {e.code().name}: {e.details()}", file=sys.stderr)
        return 1
    finally:
        client.close()


if __name__ == "__main__":
    sys.exit(main())
