#!/usr/bin/python3
"""End-to-end test of the Python client (mambabev_client.py).

ServerBinaryTest runs build/bin/mambabev-server (or $MAMBABEV_SERVER_BINARY) as a subprocess on an
ephemeral port and streams scenes to it; SecureServerBinaryTest runs it with TLS (certificates
made by openssl) and bearer tokens; RetryPolicyTest runs an in-process Python server of the
same service that refuses frames and streams, to check the client's RESOURCE_EXHAUSTED handling,
and StreamWindowTest one that holds its answers, to check the client's window of frames in flight.
The stubs are generated from $MAMBABEV_PROTO_DIR (default: the repository's proto/).

Exit status 77 (CTest's SKIP_RETURN_CODE) when Debian's python3-grpcio, python3-grpc-tools or
python3-pil is not installed, and SecureServerBinaryTest skipped without openssl; under CI=true
(tools/setup.sh installs all of them) each of these is a failure instead.
"""

import base64
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import unittest
from concurrent import futures

# Under CI every dependency is installed by tools/setup.sh, so a skip would hide a missing one.
IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")

try:
    import grpc
    import grpc_tools  # noqa: F401  (the stubs are generated with it)
    import PIL  # noqa: F401  (JPEG encoding)
except ImportError as missing:
    print(f"{'failed' if IN_CI else 'skipped'}: {missing} "
          "(install python3-grpcio python3-grpc-tools python3-pil)", file=sys.stderr)
    sys.exit(1 if IN_CI else 77)

sys.dont_write_bytecode = True  # leave no __pycache__ in the source tree
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import mambabev_client  # noqa: E402
import mcap_recorder  # noqa: E402

_REPO = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
SERVER_BINARY = os.environ.get("MAMBABEV_SERVER_BINARY",
                               os.path.join(_REPO, "build", "bin", "mambabev-server"))
pb2, pb2_grpc = mambabev_client.load_stubs(os.environ.get("MAMBABEV_PROTO_DIR"))

OK = 0
INVALID_ARGUMENT = grpc.StatusCode.INVALID_ARGUMENT.value[0]
FAILED_PRECONDITION = grpc.StatusCode.FAILED_PRECONDITION.value[0]
OUT_OF_RANGE = grpc.StatusCode.OUT_OF_RANGE.value[0]
RESOURCE_EXHAUSTED = grpc.StatusCode.RESOURCE_EXHAUSTED.value[0]
UNAVAILABLE = grpc.StatusCode.UNAVAILABLE.value[0]


def require_server_binary():
    """Skips the calling test class without a server binary, unless one was named explicitly
    ($MAMBABEV_SERVER_BINARY, as CTest does): then it must exist."""
    if os.access(SERVER_BINARY, os.X_OK):
        return
    if "MAMBABEV_SERVER_BINARY" in os.environ:
        raise FileNotFoundError(f"no server binary at {SERVER_BINARY}")
    raise unittest.SkipTest(f"no server binary at {SERVER_BINARY}")


class ServerProcess:
    """The server binary as a subprocess, its stderr drained by a thread (kept in `log`)."""

    _PORT_LINE = re.compile(r" listening port=(\d+)")  # the server's `listening` log line

    def __init__(self, flags, timeout_s=60.0):
        self.log = []
        self._port = None
        self._port_seen = threading.Event()
        self.process = subprocess.Popen([SERVER_BINARY, "--listen=127.0.0.1:0"] + flags,
                                        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                        stderr=subprocess.PIPE, text=True)
        self._reader = threading.Thread(target=self._read_stderr, daemon=True)
        self._reader.start()
        if not self._port_seen.wait(timeout_s) or self._port is None:
            self.stop()
            raise RuntimeError(f"{SERVER_BINARY} reported no port:\n{''.join(self.log)}")
        self.port = self._port

    def _read_stderr(self):
        for line in self.process.stderr:
            self.log.append(line)
            match = self._PORT_LINE.search(line)
            if match and self._port is None:
                self._port = int(match.group(1))
                self._port_seen.set()
        self._port_seen.set()  # the process ended

    def stop(self, timeout_s=20.0):
        """SIGTERM, then SIGKILL after timeout_s; returns the exit status."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self._reader.join(5.0)
        return self.process.returncode


class ServerBinaryTest(unittest.TestCase):
    MAX_MESSAGE_BYTES = 2 << 20

    @classmethod
    def setUpClass(cls):
        require_server_binary()
        # Every frame of these tests fits in 2 MiB (raw ones are ~0.5 MiB) but the oversized one.
        cls.server = ServerProcess(["--metrics_listen=", "--preset=small", "--threads=1",
                                    "--max_session_fps=0",
                                    f"--max_message_bytes={cls.MAX_MESSAGE_BYTES}"])
        cls.client = mambabev_client.MambaBevClient(f"127.0.0.1:{cls.server.port}")
        try:
            cls.client.wait_until_serving(timeout_s=90.0)
            cls.model = cls.client.get_model_info()
        except BaseException:
            cls.client.close()
            cls.server.stop()
            raise

    @classmethod
    def tearDownClass(cls):
        cls.client.close()
        status = cls.server.stop()
        if status != 0:
            raise AssertionError(f"server exited with {status}:\n{''.join(cls.server.log)}")

    def scene(self, session, frames):
        return mambabev_client.synthetic_scene(self.model, session, frames)

    def test_model_info_describes_valid_frames(self):
        self.assertEqual(self.model.preset, "small")
        self.assertEqual(self.model.num_cameras, len(self.model.camera_names))
        self.assertGreater(self.model.content_width, 0)
        self.assertGreater(self.model.content_height, 0)

    def test_scene_of_three_frames_then_end_session(self):
        session = "py-e2e-scene"
        outcomes = list(self.client.stream_scene(session, self.scene(session, 3)))

        self.assertEqual([o.number for o in outcomes], [0, 1, 2])
        for o in outcomes:
            self.assertEqual(o.code, OK, o.line())
            self.assertEqual(o.result.session_id, session)
            self.assertGreater(o.result.batch_size, 0)
            self.assertLessEqual(len(o.result.detections), self.model.max_detections)
            scores = [d.score for d in o.result.detections]
            self.assertEqual(scores, sorted(scores, reverse=True))
        self.assertEqual([o.result.frame_index for o in outcomes], [0, 1, 2])
        self.assertEqual([o.result.used_history for o in outcomes], [False, True, True])
        self.assertEqual([o.result.timestamp_us for o in outcomes], [0, 500_000, 1_000_000])

        listed = {s.session_id: s for s in self.client.list_sessions()}
        self.assertIn(session, listed)
        self.assertEqual(listed[session].frames_processed, 3)
        self.assertEqual(listed[session].frame_index, 2)

        ended = self.client.end_session(session)
        self.assertEqual(ended.session_id, session)
        self.assertEqual(ended.frames_processed, 3)
        with self.assertRaises(grpc.RpcError) as raised:
            self.client.describe_session(session)
        self.assertEqual(raised.exception.code(), grpc.StatusCode.NOT_FOUND)

    def test_scene_recorded_as_mcap_reads_back_with_the_independent_reader(self):
        session = "py-mcap-scene"
        frames = self.scene(session, 3)
        out_dir = tempfile.mkdtemp(prefix="mambabev-py-mcap-")
        path = os.path.join(out_dir, "scene.mcap")
        try:
            recorder = mcap_recorder.SceneRecorder(path)
            for frame in frames:
                recorder.record_frame(frame)
            results = []
            for outcome in self.client.stream_scene(session, frames):
                self.assertEqual(outcome.code, OK, outcome.line())
                recorder.record_result(outcome.result)
                results.append(outcome.result)
            recorder.close()
            read = subprocess.run(
                ["node", os.path.join(_REPO, "tests", "mcap", "read_mcap.mjs"), path],
                capture_output=True, text=True, timeout=60)
            self.assertEqual(read.returncode, 0, read.stderr)
        finally:
            shutil.rmtree(out_dir, ignore_errors=True)
        recording = json.loads(read.stdout)
        topics = {c["id"]: c["topic"] for c in recording["channels"]}
        by_topic = {}
        for m in recording["messages"]:
            by_topic.setdefault(topics[m["channelId"]], []).append(json.loads(m["data"]))
        cameras = len(self.model.camera_names)
        self.assertEqual(len(by_topic["/tf"]), 3 * (1 + cameras))
        front = self.model.camera_names[0]
        self.assertEqual(len(by_topic[f"/{front}/image"]), 3)
        # The images exactly as sent, in log-time order.
        self.assertEqual(base64.b64decode(by_topic[f"/{front}/image"][2]["data"]),
                         frames[2].cameras[0].data)
        self.assertEqual(len(by_topic["/detections"]), 3)
        for update, result in zip(by_topic["/detections"], results):
            self.assertEqual(len(update["entities"]), len(result.detections) + 1)
        self.assertEqual(recording["statistics"]["messageCount"],
                         str(sum(len(v) for v in by_topic.values())))

    def test_invalid_frame_is_answered_inside_the_stream(self):
        session = "py-e2e-invalid"
        frames = self.scene(session, 3)
        del frames[1].cameras[-1]  # one camera short
        outcomes = list(self.client.stream_scene(session, frames))

        self.assertEqual([o.code for o in outcomes], [OK, INVALID_ARGUMENT, OK])
        self.assertTrue(outcomes[1].result.status.message.startswith("cameras"),
                        outcomes[1].result.status.message)
        self.assertEqual(outcomes[1].sends, 1)  # not retried
        self.assertEqual(outcomes[2].result.frame_index, 1)
        self.assertTrue(outcomes[2].result.used_history)
        self.assertEqual(self.client.describe_session(session).frames_processed, 2)
        self.client.end_session(session)

    def test_unknown_session_restarts_the_scene(self):
        session = "py-e2e-restart"
        frames = self.scene(session, 3)
        frames[0].start_of_scene = False  # the server does not know this session
        outcomes = list(self.client.stream_scene(session, frames, window=1))

        self.assertEqual([o.code for o in outcomes], [FAILED_PRECONDITION, OK, OK])
        self.assertEqual(outcomes[0].sends, 1)  # not resent
        self.assertEqual(outcomes[1].result.frame_index, 0)
        self.assertFalse(outcomes[1].result.used_history)
        self.assertEqual(outcomes[2].result.frame_index, 1)
        self.assertTrue(outcomes[2].result.used_history)
        self.client.end_session(session)

    def test_frame_over_the_message_size_limit_is_not_resent(self):
        # gRPC ends the stream RESOURCE_EXHAUSTED without the server's retry-delay-ms hint: the
        # client must stop with a clear error rather than reopen the stream and resend the frame.
        session = "py-e2e-oversized"
        frames = self.scene(session, 2)
        frames[0].cameras[0].data = bytes(3 << 20)  # never decoded: gRPC refuses the message
        big = frames[0].ByteSize()
        self.assertGreater(big, self.MAX_MESSAGE_BYTES)
        calls = []
        stream_scene = self.client.stub.StreamScene

        def counting(*args, **kwargs):
            calls.append(1)
            return stream_scene(*args, **kwargs)

        self.client.stub.StreamScene = counting
        try:
            started = time.monotonic()
            with self.assertRaises(mambabev_client.MessageTooLargeError) as raised:
                list(self.client.stream_scene(session, frames, max_attempts=4))
            took = time.monotonic() - started
        finally:
            self.client.stub.StreamScene = stream_scene
        error = raised.exception
        self.assertIsInstance(error, grpc.RpcError)
        self.assertEqual(error.code(), grpc.StatusCode.RESOURCE_EXHAUSTED)
        self.assertIn("--max_message_bytes", error.details())
        self.assertIn("not retried", error.details())
        self.assertEqual(error.cause.code(), grpc.StatusCode.RESOURCE_EXHAUSTED)
        self.assertEqual(error.frame_number, 0)
        self.assertEqual(error.frame_bytes, big)
        self.assertEqual(len(calls), 1)  # one stream: the frame was sent once
        self.assertLess(took, 10.0)
        with self.assertRaises(grpc.RpcError) as missing:
            self.client.describe_session(session)  # nothing reached the service
        self.assertEqual(missing.exception.code(), grpc.StatusCode.NOT_FOUND)

    def test_session_named_by_metadata_only(self):
        session = "py-e2e-metadata"
        frame = mambabev_client.synthetic_frame(self.model, "", 0, start_of_scene=True)
        result = self.client.detect(frame, session_id=session)
        self.assertEqual(result.session_id, session)
        self.assertEqual(result.frame_index, 0)
        self.assertEqual(self.client.end_session(session).frames_processed, 1)

    def test_encodings_give_the_same_input(self):
        session = "py-e2e-encodings"
        png = mambabev_client.synthetic_frame(self.model, session, 0, True, encoding="png")
        raw = mambabev_client.synthetic_frame(self.model, session, 0, True, encoding="raw")
        first = self.client.detect(png)
        second = self.client.detect(raw)
        self.assertEqual([d.score for d in first.detections],
                         [d.score for d in second.detections])
        self.client.end_session(session)


def make_certificates(directory):
    """A CA and a server certificate it signed for 127.0.0.1 (openssl); returns the paths
    (ca.pem, server.pem, server.key)."""
    ca, cert, key = (os.path.join(directory, n) for n in ("ca.pem", "server.pem", "server.key"))
    ext = os.path.join(directory, "server.ext")
    with open(ext, "w") as f:
        f.write("subjectAltName=IP:127.0.0.1,DNS:localhost\n")
    new_key = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    csr = os.path.join(directory, "server.csr")
    for command in (
            ["openssl", "req", "-x509", *new_key, "-keyout", os.path.join(directory, "ca.key"),
             "-out", ca, "-days", "2", "-subj", "/CN=mambabev-python-test-ca"],
            ["openssl", "req", *new_key, "-keyout", key, "-out", csr, "-subj", "/CN=localhost"],
            ["openssl", "x509", "-req", "-in", csr, "-CA", ca, "-CAkey",
             os.path.join(directory, "ca.key"), "-CAcreateserial", "-out", cert, "-days", "2",
             "-extfile", ext]):
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    return ca, cert, key


class SecureServerBinaryTest(unittest.TestCase):
    """The server with TLS and bearer tokens: the client's --ca_file and --token paths."""

    TOKEN = "python-client-token"

    @classmethod
    def setUpClass(cls):
        require_server_binary()
        if shutil.which("openssl") is None:
            if IN_CI:
                raise FileNotFoundError("no openssl to make certificates (tools/setup.sh installs it)")
            raise unittest.SkipTest("no openssl to make certificates")
        cls.directory = tempfile.TemporaryDirectory(prefix="mambabev_py_tls_")
        cls.ca, cert, key = make_certificates(cls.directory.name)
        tokens = os.path.join(cls.directory.name, "tokens")
        with open(tokens, "w") as f:
            f.write(f"{cls.TOKEN} tenant-a\n")
        cls.server = ServerProcess(["--metrics_listen=", "--preset=small", "--threads=1",
                                    "--max_session_fps=0", f"--tls_cert_file={cert}",
                                    f"--tls_key_file={key}", f"--auth_tokens_file={tokens}"])
        cls.target = f"127.0.0.1:{cls.server.port}"

    @classmethod
    def tearDownClass(cls):
        status = cls.server.stop()
        cls.directory.cleanup()
        if status != 0:
            raise AssertionError(f"server exited with {status}:\n{''.join(cls.server.log)}")

    def test_tls_with_token(self):
        with mambabev_client.MambaBevClient(self.target, ca_file=self.ca,
                                            token=self.TOKEN) as client:
            client.wait_until_serving(timeout_s=90.0)
            model = client.get_model_info()
            session = "py-e2e-tls"
            outcomes = list(client.stream_scene(
                session, mambabev_client.synthetic_scene(model, session, 2)))
            self.assertEqual([o.code for o in outcomes], [OK, OK])
            self.assertEqual([s.session_id for s in client.list_sessions()], [session])
            self.assertEqual(client.end_session(session).frames_processed, 2)

    def test_tls_without_token_is_unauthenticated(self):
        with mambabev_client.MambaBevClient(self.target, ca_file=self.ca) as client:
            client.wait_until_serving(timeout_s=90.0)  # health needs no token
            with self.assertRaises(grpc.RpcError) as raised:
                client.get_model_info()
            self.assertEqual(raised.exception.code(), grpc.StatusCode.UNAUTHENTICATED)


class FakeService(pb2_grpc.MambaBEVServicer):
    """StreamScene refusing the first `refuse_streams` streams (RESOURCE_EXHAUSTED with
    retry-delay-ms trailing metadata, or without it, as gRPC's own message size refusal, when
    not `stream_hint`) and the first `refuse_frames` frames it reads (per-frame
    RESOURCE_EXHAUSTED with retry_delay_ms); with `drain_after`, its first stream answers every
    frame after that many per-frame UNAVAILABLE, as a draining replica does; other frames are
    admitted in timestamp order, the session's state kept across streams (a restored session)."""

    def __init__(self, refuse_streams=0, refuse_frames=0, retry_delay_ms=20, stream_hint=True,
                 drain_after=None):
        self.drain_after = drain_after  # the first stream answers UNAVAILABLE after this many
        self.refuse_streams = refuse_streams
        self.stream_hint = stream_hint
        self.refuse_frames = refuse_frames
        self.retry_delay_ms = retry_delay_ms
        self.session_ids = []  # x-session-id of each stream
        self.received = []  # timestamp_us of each frame read
        self.last_timestamp_us = None
        self.frame_index = -1

    def StreamScene(self, request_iterator, context):
        self.session_ids.append(dict(context.invocation_metadata()).get("x-session-id"))
        if self.refuse_streams > 0:
            self.refuse_streams -= 1
            if self.stream_hint:
                context.set_trailing_metadata((("retry-delay-ms", str(self.retry_delay_ms)),))
                context.abort(grpc.StatusCode.RESOURCE_EXHAUSTED, "too many streams")
            context.abort(grpc.StatusCode.RESOURCE_EXHAUSTED, "Received message larger than max")
        first_stream = len(self.session_ids) == 1
        answered = 0
        for frame in request_iterator:
            self.received.append(frame.timestamp_us)
            result = pb2.FrameResult(session_id=frame.session_id,
                                     timestamp_us=frame.timestamp_us, batch_size=1)
            answered += 1
            if first_stream and self.drain_after is not None and answered > self.drain_after:
                result.status.code = UNAVAILABLE
                result.status.message = "the server is shutting down; retry on another replica"
            elif self.refuse_frames > 0:
                self.refuse_frames -= 1
                result.status.code = RESOURCE_EXHAUSTED
                result.status.message = "queue full"
                result.status.retry_delay_ms = self.retry_delay_ms
            elif (self.last_timestamp_us is not None and not frame.start_of_scene
                  and frame.timestamp_us <= self.last_timestamp_us):
                result.status.code = OUT_OF_RANGE
                result.status.message = "timestamp_us: not after the previous frame"
            else:
                self.frame_index = 0 if frame.start_of_scene else self.frame_index + 1
                self.last_timestamp_us = frame.timestamp_us
                result.frame_index = self.frame_index
                result.used_history = self.frame_index > 0
            yield result


class WindowProbeService(pb2_grpc.MambaBEVServicer):
    """StreamScene reading frames as fast as they come and holding its answers until `hold`
    frames are unanswered (or the scene's `frames` have all been read), then answering the
    oldest after a pause in which a client sending beyond its window would be read further.
    `max_unanswered` is the most frames read and not yet answered, seen each time a frame was
    read."""

    def __init__(self, hold, frames):
        self.hold = hold
        self.frames = frames
        self.max_unanswered = 0
        self._received = []  # timestamp_us of each frame read
        self._answered = 0  # results yielded (counted before the yield)
        self._reads_done = False
        self._changed = threading.Condition()

    def _read(self, request_iterator):
        for frame in request_iterator:
            with self._changed:
                self._received.append(frame.timestamp_us)
                self.max_unanswered = max(self.max_unanswered,
                                          len(self._received) - self._answered)
                self._changed.notify_all()
        with self._changed:
            self._reads_done = True
            self._changed.notify_all()

    def StreamScene(self, request_iterator, context):
        reader = threading.Thread(target=self._read, args=(request_iterator,), daemon=True)
        reader.start()
        while True:
            with self._changed:
                self._changed.wait_for(lambda: self._reads_done
                                       or len(self._received) == self.frames
                                       or len(self._received) - self._answered >= self.hold)
            time.sleep(0.002)
            with self._changed:
                if self._answered == len(self._received):
                    break  # reads done, every frame answered
                index = self._answered
                self._answered += 1
                timestamp_us = self._received[index]
            yield pb2.FrameResult(session_id="py-window", timestamp_us=timestamp_us,
                                  frame_index=index, batch_size=1)
        reader.join()


def serve(test, service):
    """Starts `service` on an in-process server for the duration of `test`; returns a client."""
    server = grpc.server(futures.ThreadPoolExecutor(max_workers=4))
    pb2_grpc.add_MambaBEVServicer_to_server(service, server)
    port = server.add_insecure_port("127.0.0.1:0")
    server.start()
    test.addCleanup(server.stop, None)
    client = mambabev_client.MambaBevClient(f"127.0.0.1:{port}")
    test.addCleanup(client.close)
    return client


def fake_frames(count):
    model = pb2.ModelInfo(camera_names=["CAM_FRONT"], content_width=8, content_height=4)
    return mambabev_client.synthetic_scene(model, "", count, encoding="raw")


class StreamWindowTest(unittest.TestCase):
    def check_window(self, expected, **window):
        """Streams with `window` (the default when empty) to a server holding `expected`."""
        service = WindowProbeService(hold=expected, frames=12)
        client = serve(self, service)
        outcomes = list(client.stream_scene("py-window", fake_frames(12), stream_timeout_s=20.0,
                                            **window))

        self.assertEqual([o.code for o in outcomes], [OK] * 12)
        self.assertEqual([o.result.frame_index for o in outcomes], list(range(12)))
        self.assertEqual(service.max_unanswered, expected)

    def test_default_window_is_the_servers_in_flight_default(self):
        self.check_window(4)

    def test_window_bounds_the_frames_in_flight(self):
        self.check_window(2, window=2)


class RetryPolicyTest(unittest.TestCase):
    def start(self, service):
        return serve(self, service)

    @staticmethod
    def frames(count):
        return fake_frames(count)

    def test_refused_frames_are_resent_after_the_hint(self):
        service = FakeService(refuse_frames=2, retry_delay_ms=30)
        client = self.start(service)
        started = time.monotonic()
        outcomes = list(client.stream_scene("py-fake", self.frames(3), window=2))

        self.assertGreaterEqual(time.monotonic() - started, 0.03)
        self.assertEqual([o.number for o in outcomes], [0, 1, 2])
        self.assertEqual([o.code for o in outcomes], [OK, OK, OK])
        self.assertEqual([o.sends for o in outcomes], [2, 2, 1])
        self.assertEqual([o.result.frame_index for o in outcomes], [0, 1, 2])
        self.assertEqual(service.received, [0, 500_000, 0, 500_000, 1_000_000])
        self.assertEqual(service.session_ids, ["py-fake"])

    def test_refusal_is_final_once_a_later_frame_was_admitted(self):
        service = FakeService(refuse_frames=2)
        client = self.start(service)
        outcomes = list(client.stream_scene("py-fake", self.frames(3), window=3))

        self.assertEqual([o.number for o in outcomes], [0, 1, 2])
        self.assertEqual([o.code for o in outcomes], [RESOURCE_EXHAUSTED, RESOURCE_EXHAUSTED, OK])
        self.assertEqual(service.received, [0, 500_000, 1_000_000])  # nothing resent

    def test_attempts_are_bounded(self):
        service = FakeService(refuse_frames=100, retry_delay_ms=1)
        client = self.start(service)
        outcomes = list(client.stream_scene("py-fake", self.frames(1), max_attempts=3))

        self.assertEqual([o.code for o in outcomes], [RESOURCE_EXHAUSTED])
        self.assertEqual(outcomes[0].sends, 3)
        self.assertEqual(outcomes[0].result.status.retry_delay_ms, 1)

    def test_refused_stream_is_reopened(self):
        service = FakeService(refuse_streams=1)
        client = self.start(service)
        outcomes = list(client.stream_scene("py-fake", self.frames(2)))

        self.assertEqual([o.code for o in outcomes], [OK, OK])
        self.assertEqual([o.sends for o in outcomes], [1, 1])
        self.assertEqual(service.session_ids, ["py-fake", "py-fake"])

    def test_refused_stream_without_the_hint_is_not_reopened(self):
        service = FakeService(refuse_streams=1, stream_hint=False)
        client = self.start(service)
        with self.assertRaises(mambabev_client.MessageTooLargeError) as raised:
            list(client.stream_scene("py-fake", self.frames(2), max_attempts=4))

        self.assertEqual(raised.exception.code(), grpc.StatusCode.RESOURCE_EXHAUSTED)
        self.assertIn("Received message larger than max", raised.exception.details())
        self.assertEqual(service.session_ids, ["py-fake"])  # one stream
        self.assertEqual(service.received, [])

    def test_frames_answered_unavailable_are_resent_on_a_new_stream(self):
        service = FakeService(drain_after=2)
        client = self.start(service)
        outcomes = list(client.stream_scene("py-fake", self.frames(5), window=2,
                                            stream_initial_backoff_ms=1))

        self.assertEqual([o.number for o in outcomes], [0, 1, 2, 3, 4])
        self.assertEqual([o.code for o in outcomes], [OK] * 5)
        self.assertEqual([o.result.frame_index for o in outcomes], [0, 1, 2, 3, 4])
        # Frame 2 (and frame 3, sent before frame 2's answer came) were refused and resent.
        self.assertEqual([o.sends for o in outcomes], [1, 1, 2, 2, 1])
        self.assertEqual(service.session_ids, ["py-fake", "py-fake"])
        self.assertEqual(service.received, [0, 500_000, 1_000_000, 1_500_000, 1_000_000,
                                            1_500_000, 2_000_000])

    def test_health_response_parsing(self):
        self.assertEqual(mambabev_client._health_status(b""), 0)
        self.assertEqual(mambabev_client._health_status(b"\x08\x01"), 1)
        self.assertEqual(mambabev_client._health_status(b"\x12\x02ab\x08\x02"), 2)


if __name__ == "__main__":
    unittest.main(verbosity=2)
