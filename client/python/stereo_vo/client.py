"""The stereo_vo client: a small typed API over the vo.v1 gRPC stubs.

Threading: a Client may be shared by threads (the channel and the stubs are
thread-safe). A TrackStream or WatchStream is consumed by one thread.
"""

from __future__ import annotations

import collections
import json
import threading
import time
from typing import Any, Dict, Iterable, Iterator, List, Optional, Union

import grpc

from ._proto import visual_odometry_pb2 as pb
from ._proto import visual_odometry_pb2_grpc as pb_grpc
from .types import (Calibration, Frame, Pose, Session, UnavailableError, VoError,
                    rigid3_from_matrix)

SessionLike = Union[Session, str]

SESSION_METADATA_KEY = "x-vo-session"
OWNER_METADATA_KEY = "x-vo-owner"
MAX_OWNER_REDIRECTS = 3  # per call, as vo_client

# A broken stream is resumed on these codes, as the C++ client does
# (client/src/stream_client.cc, IsRetryable): the link dropped, the server
# restarted or drained, a proxy reset the stream, or an attempt stalled.
RETRYABLE_CODES = frozenset({
    grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.CANCELLED, grpc.StatusCode.ABORTED,
    grpc.StatusCode.INTERNAL, grpc.StatusCode.UNKNOWN, grpc.StatusCode.DEADLINE_EXCEEDED})

# CreateSession is retried by gRPC itself on UNAVAILABLE (a connection that
# drops while the call is on its way); at worst this leaves an orphan session
# that the server evicts when idle.
_SERVICE_CONFIG = json.dumps({"methodConfig": [{
    "name": [{"service": "vo.v1.VisualOdometry", "method": "CreateSession"}],
    "retryPolicy": {"maxAttempts": 4, "initialBackoff": "0.2s", "maxBackoff": "1s",
                    "backoffMultiplier": 2, "retryableStatusCodes": ["UNAVAILABLE"]}}]})


def _session_id(session: SessionLike) -> str:
    return session.id if isinstance(session, Session) else str(session)


def _host_of(target: str) -> str:
    for prefix in ("dns:///", "dns:"):
        if target.startswith(prefix):
            target = target[len(prefix):]
    if target.startswith("["):
        return target[1:target.index("]")]
    return target.rsplit(":", 1)[0] if target.count(":") == 1 else target


def _read(path: Optional[str]) -> Optional[bytes]:
    if path is None:
        return None
    with open(path, "rb") as f:
        return f.read()


class Client:
    """A connection to vo_server.

    target: "HOST:PORT" (or any gRPC target URI). token: sent as
    `authorization: Bearer <token>` on every call (use TLS off loopback).
    tls_ca: PEM file of the CA that signed the server's certificate; giving
    it (or tls_cert/tls_key for mutual TLS) switches to TLS. timeout_s: the
    deadline of each unary call. Keepalive notices a dead link within ~15 s.
    """

    def __init__(self, target: str, token: Optional[str] = None, tls_ca: Optional[str] = None,
                 tls_cert: Optional[str] = None, tls_key: Optional[str] = None,
                 ssl_target_name: Optional[str] = None, timeout_s: float = 30.0,
                 max_receive_message_bytes: int = 64 << 20):
        if (tls_cert is None) != (tls_key is None):
            raise ValueError("tls_cert and tls_key go together")
        self.target = target
        self.timeout_s = timeout_s
        self._token = token
        self._tls = tls_ca is not None or tls_cert is not None
        self._credentials = (grpc.ssl_channel_credentials(
            root_certificates=_read(tls_ca), private_key=_read(tls_key),
            certificate_chain=_read(tls_cert)) if self._tls else None)
        self._ssl_target_name = ssl_target_name
        self._max_receive = max_receive_message_bytes
        self._channel = self._make_channel(target, ssl_target_name)
        self._stub = pb_grpc.VisualOdometryStub(self._channel)
        self._lock = threading.Lock()
        self._routes: Dict[str, tuple] = {}  # session id -> (owner, channel, stub)

    # -- connection --------------------------------------------------------

    def _make_channel(self, target: str, ssl_target_name: Optional[str]) -> grpc.Channel:
        options = [
            ("grpc.keepalive_time_ms", 10000), ("grpc.keepalive_timeout_ms", 5000),
            ("grpc.keepalive_permit_without_calls", 1), ("grpc.http2.max_pings_without_data", 0),
            ("grpc.max_receive_message_length", self._max_receive),
            # Reconnect quickly after a drop; track() adds its own backoff.
            ("grpc.initial_reconnect_backoff_ms", 100), ("grpc.max_reconnect_backoff_ms", 2000),
            ("grpc.enable_retries", 1), ("grpc.service_config", _SERVICE_CONFIG)]
        if not self._tls:
            return grpc.insecure_channel(target, options=options)
        if ssl_target_name:
            options.append(("grpc.ssl_target_name_override", ssl_target_name))
        return grpc.secure_channel(target, self._credentials, options=options)

    def close(self) -> None:
        """Closes the channels; open streams end with CANCELLED."""
        with self._lock:
            routes, self._routes = self._routes, {}
        for _, channel, _ in routes.values():
            channel.close()
        self._channel.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def wait_ready(self, timeout_s: float = 30.0) -> None:
        """Blocks until the channel is connected (UnavailableError otherwise)."""
        try:
            grpc.channel_ready_future(self._channel).result(timeout=timeout_s)
        except grpc.FutureTimeoutError:
            raise UnavailableError(grpc.StatusCode.UNAVAILABLE,
                                   f"no connection to {self.target} within {timeout_s} s")

    def _metadata(self, session_id: str = "") -> List[tuple]:
        md = []
        if self._token:
            md.append(("authorization", "Bearer " + self._token))
        if session_id:
            md.append((SESSION_METADATA_KEY, session_id))
        return md

    def _stub_for(self, session_id: str) -> pb_grpc.VisualOdometryStub:
        with self._lock:
            route = self._routes.get(session_id)
        return route[2] if route else self._stub

    def _follow_owner(self, session_id: str, owner: str, redirects: int) -> bool:
        """Sends later calls about the session to `owner` (another replica
        named in x-vo-owner), unless that is where they already go or
        `redirects` reached MAX_OWNER_REDIRECTS."""
        if not owner or redirects >= MAX_OWNER_REDIRECTS:
            return False
        with self._lock:
            route = self._routes.get(session_id)
            if owner == (route[0] if route else self.target):
                return False
            # The owner's certificate is checked against the configured name,
            # not the owner's (pod) address.
            name = self._ssl_target_name or (_host_of(self.target) if self._tls else None)
            channel = self._make_channel(owner, name)
            self._routes[session_id] = (owner, channel, pb_grpc.VisualOdometryStub(channel))
        if route:
            route[1].close()
        return True

    def _call(self, rpc: str, request, session_id: str = "", timeout_s: Optional[float] = None):
        """One unary call, following owner redirects; VoError on failure."""
        redirects = 0
        while True:
            method = getattr(self._stub_for(session_id) if session_id else self._stub, rpc)
            try:
                return method(request, metadata=self._metadata(session_id),
                              timeout=self.timeout_s if timeout_s is None else timeout_s)
            except grpc.RpcError as e:
                error = VoError.from_rpc_error(e, rpc)
                if (error.code == grpc.StatusCode.UNAVAILABLE and
                        self._follow_owner(session_id, error.owner, redirects)):
                    redirects += 1
                    continue
                raise error from None

    # -- sessions ----------------------------------------------------------

    def create_session(self, calibration: Union[Calibration, pb.Calibration,
                                                pb.RectifiedCalibration, pb.RawCalibration],
                       options: Union[None, pb.OdometryOptions, Dict[str, Any]] = None,
                       label: str = "", world_from_cam0=None) -> Session:
        """Creates a session for one stereo rig.

        options: a vo.v1.OdometryOptions, or a dict in its JSON form (e.g.
        {"features": {"fastThreshold": 20}}); unset fields take the server's
        defaults, and Session.resolved_options has them all. world_from_cam0:
        4x4 pose of the first left camera in your world (default identity).
        InvalidArgumentError carries the server's reason for a bad calibration.
        """
        request = pb.CreateSessionRequest(label=label)
        if isinstance(calibration, Calibration):
            request.calibration.CopyFrom(calibration.to_proto())
        elif isinstance(calibration, pb.Calibration):
            request.calibration.CopyFrom(calibration)
        elif isinstance(calibration, pb.RectifiedCalibration):
            request.calibration.rectified.CopyFrom(calibration)
        elif isinstance(calibration, pb.RawCalibration):
            request.calibration.raw.CopyFrom(calibration)
        else:
            raise TypeError(f"calibration must be a Calibration or a vo.v1 message, "
                            f"not {type(calibration).__name__}")
        if isinstance(options, dict):
            from google.protobuf import json_format
            request.options.CopyFrom(json_format.ParseDict(options, pb.OdometryOptions()))
        elif options is not None:
            request.options.CopyFrom(options)
        if world_from_cam0 is not None:
            request.world_from_cam0.CopyFrom(rigid3_from_matrix(world_from_cam0))
        response = self._call("CreateSession", request)
        return Session(response.session_id, Calibration.from_proto(response.rectified_calibration),
                       response.limits, response.resolved_options, response)

    def close_session(self, session: SessionLike) -> pb.SessionInfo:
        """Closes a session; returns its final counters. NotFoundError if it is gone."""
        sid = _session_id(session)
        response = self._call("CloseSession", pb.CloseSessionRequest(session_id=sid), sid)
        with self._lock:
            route = self._routes.pop(sid, None)
        if route:
            route[1].close()
        return response.session

    def list_sessions(self) -> List[pb.SessionInfo]:
        """This replica's sessions (those of this token's principal) and their
        counters (frames_processed, frames_replayed, ...)."""
        return list(self._call("ListSessions", pb.ListSessionsRequest()).sessions)

    def session_info(self, session: SessionLike) -> Optional[pb.SessionInfo]:
        sid = _session_id(session)
        return next((s for s in self.list_sessions() if s.session_id == sid), None)

    def trajectory(self, session: SessionLike) -> List[Pose]:
        """Every processed frame's pose so far, in frame order."""
        sid = _session_id(session)
        response = self._call("GetTrajectory", pb.GetTrajectoryRequest(session_id=sid), sid)
        return [Pose.from_proto(p) for p in response.poses]

    def trajectory_text(self, session: SessionLike, text_format: str = "tum") -> str:
        """The trajectory as the server formats it: "tum" or "kitti"."""
        formats = {"tum": pb.TRAJECTORY_FORMAT_TUM, "kitti": pb.TRAJECTORY_FORMAT_KITTI}
        sid = _session_id(session)
        return self._call("GetTrajectory", pb.GetTrajectoryRequest(
            session_id=sid, text_format=formats[text_format]), sid).text

    # -- streams -----------------------------------------------------------

    def track(self, session: SessionLike, frames: Iterable[Union[Frame, pb.Frame]],
              window: int = 4, start_index: int = 0, max_reconnects: int = 5,
              initial_backoff_s: float = 0.2, max_backoff_s: float = 5.0,
              attempt_timeout_s: Optional[float] = None) -> "TrackStream":
        """Streams `frames` to the session and yields one Pose per frame, in
        frame order (iterate the returned TrackStream).

        Frames are read from `frames` on a background thread, `window` of
        them in flight. When the link drops (or the server restarts, drains,
        or a proxy resets the stream) it reconnects with backoff and resends
        the frames that have no answer: the server answers those it already
        processed from its trajectory (Pose.replayed), so no frame is
        processed twice and none is missing. Frames without an index get
        the previous one + 1, starting at `start_index`.

        A per-frame problem (a bad image, a timestamp that does not
        increase) is a Pose with .error set; the stream goes on. Errors that
        end the stream raise VoError: NotFoundError (unknown/closed session),
        UnavailableError (more than `max_reconnects` attempts in a row
        without an answer), or the server's code and message otherwise."""
        sid = _session_id(session)
        if isinstance(session, Session) and session.limits.max_frames_in_flight:
            window = min(window, session.limits.max_frames_in_flight)
        return TrackStream(self, sid, frames, max(1, window), start_index, max_reconnects,
                           initial_backoff_s, max_backoff_s, attempt_timeout_s)

    def watch(self, session: SessionLike, from_frame: Optional[int] = None,
              max_reconnects: int = 5) -> "WatchStream":
        """Follows a session: with from_frame, first its stored poses from
        that index, then every new pose, in order and without gaps. The
        iteration ends when the session is closed or evicted. A dropped link
        is resumed from the next frame index. The call starts now, so poses
        produced after watch() returns are never missed."""
        return WatchStream(self, _session_id(session), from_frame, max_reconnects)


class _Attempt:
    """One Track RPC of a TrackStream."""

    def __init__(self):
        self.ended = False  # under TrackStream._cv: its request iterator stops
        self.call = None


class TrackStream:
    """Iterator of Poses from Client.track(). Counters: num_reconnects,
    num_redirects, num_replayed, num_frame_errors. close() ends it early."""

    def __init__(self, client: Client, session_id: str, frames, window: int, start_index: int,
                 max_reconnects: int, initial_backoff_s: float, max_backoff_s: float,
                 attempt_timeout_s: Optional[float]):
        self.session_id = session_id
        self.num_reconnects = 0
        self.num_redirects = 0
        self.num_replayed = 0
        self.num_frame_errors = 0
        self._client = client
        self._source = iter(frames)
        self._window = window
        self._capacity = window + 4  # frames loaded ahead of the window
        self._next_index = start_index
        self._max_reconnects = max_reconnects
        self._initial_backoff_s = initial_backoff_s
        self._backoff_s = initial_backoff_s
        self._max_backoff_s = max_backoff_s
        self._attempt_timeout_s = attempt_timeout_s
        self._cv = threading.Condition()
        # Under _cv: (index, pb.Frame) loaded or to be resent / sent on the
        # current attempt and not answered yet.
        self._unsent: collections.deque = collections.deque()
        self._unacked: collections.deque = collections.deque()
        self._producer_done = False
        self._producer_error: Optional[BaseException] = None
        self._stop = False
        self._attempt: Optional[_Attempt] = None
        self._responses = None
        self._failures = 0
        self._redirects = 0
        self._progress = False
        self._closed = False
        self._producer = threading.Thread(target=self._produce, daemon=True,
                                          name="stereo_vo-track-producer")
        self._producer.start()

    def __iter__(self) -> Iterator[Pose]:
        return self

    def __enter__(self) -> "TrackStream":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Stops reading frames and cancels the RPC. Frames already sent are
        still processed by the server."""
        if self._closed:
            return
        self._closed = True
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        self._end_attempt()

    def __del__(self):
        try:
            self.close()
        except Exception:  # interpreter shutdown
            pass

    # The producer thread: frames from the caller's iterable, converted to
    # messages, at most _capacity ahead of the answers.
    def _produce(self) -> None:
        try:
            for frame in self._source:
                with self._cv:
                    self._cv.wait_for(lambda: self._stop or (
                        len(self._unsent) + len(self._unacked) < self._capacity))
                    if self._stop:
                        return
                if isinstance(frame, pb.Frame):
                    message = pb.Frame()
                    message.CopyFrom(frame)
                    message.session_id = self.session_id
                    index = message.frame_index
                else:
                    index = self._next_index if frame.index is None else int(frame.index)
                    message = frame.to_proto(self.session_id, index)
                self._next_index = index + 1
                with self._cv:
                    self._unsent.append((index, message))
                    self._cv.notify_all()
        except BaseException as e:  # reported after the frames before it are answered
            with self._cv:
                self._producer_error = e
        finally:
            with self._cv:
                self._producer_done = True
                self._cv.notify_all()

    # The request iterator of one attempt, consumed by a gRPC thread: one
    # frame whenever the window has room; the half-close once every frame
    # is sent; nothing more once the attempt ended.
    def _requests(self, attempt: _Attempt):
        while True:
            with self._cv:
                self._cv.wait_for(lambda: attempt.ended or (
                    self._unsent and len(self._unacked) < self._window) or (
                    not self._unsent and self._producer_done))
                if attempt.ended or not self._unsent:
                    return
                item = self._unsent.popleft()
                self._unacked.append(item)
            yield item[1]

    def _start_attempt(self) -> None:
        attempt = _Attempt()
        with self._cv:
            self._attempt = attempt
        stub = self._client._stub_for(self.session_id)
        attempt.call = stub.Track(self._requests(attempt),
                                  metadata=self._client._metadata(self.session_id),
                                  timeout=self._attempt_timeout_s)
        self._responses = attempt.call

    def _end_attempt(self) -> None:
        """Ends the current attempt; its unanswered frames go back to the
        front of the queue, in order, to be resent."""
        with self._cv:
            attempt, self._attempt = self._attempt, None
            if attempt is not None:
                attempt.ended = True
            while self._unacked:
                self._unsent.appendleft(self._unacked.pop())
            self._cv.notify_all()
        self._responses = None
        if attempt is not None and attempt.call is not None:
            attempt.call.cancel()

    def _all_answered(self) -> bool:
        with self._cv:
            return self._producer_done and not self._unsent and not self._unacked

    def _finish(self):
        self.close()
        if self._producer_error is not None:
            raise self._producer_error
        raise StopIteration

    def __next__(self) -> Pose:
        while True:
            if self._closed:
                raise StopIteration
            if self._responses is None:
                if self._all_answered():
                    self._finish()
                self._start_attempt()
            try:
                update = next(self._responses)
            except StopIteration:
                if self._all_answered():
                    self._finish()
                self.close()
                raise VoError(grpc.StatusCode.INTERNAL,
                              "the server ended the stream before answering every frame",
                              "Track") from None
            except grpc.RpcError as e:
                self._end_attempt()
                self._retry_or_raise(VoError.from_rpc_error(e, "Track"))
                continue
            with self._cv:
                expected = self._unacked[0][0] if self._unacked else None
                if expected == update.frame_index:
                    self._unacked.popleft()
                    self._cv.notify_all()  # room in the window and for the producer
            if expected != update.frame_index:
                self.close()
                raise VoError(grpc.StatusCode.INTERNAL,
                              f"server answered frame {update.frame_index} but frame "
                              f"{expected} was expected next", "Track")
            self._progress = True
            pose = Pose.from_proto(update)
            self.num_replayed += pose.replayed
            self.num_frame_errors += not pose.ok
            return pose

    def _retry_or_raise(self, error: VoError) -> None:
        # Another replica owns the session: go there at once (no backoff,
        # not a failure) and resend the unanswered frames to it.
        if (error.code == grpc.StatusCode.UNAVAILABLE and
                self._client._follow_owner(self.session_id, error.owner, self._redirects)):
            self._redirects += 1
            self.num_redirects += 1
            return
        if error.code not in RETRYABLE_CODES:
            self.close()
            raise error
        if self._progress:
            self._failures = 0
            self._backoff_s = self._initial_backoff_s
        else:
            self._failures += 1
            if self._failures > self._max_reconnects:
                self.close()
                raise UnavailableError(
                    grpc.StatusCode.UNAVAILABLE,
                    f"gave up after {self._max_reconnects} failed reconnect attempts; last "
                    f"error: {error.code.name}: {error.details}", "Track") from error
        self._progress = False
        self.num_reconnects += 1
        time.sleep(self._backoff_s)
        self._backoff_s = min(2 * self._backoff_s, self._max_backoff_s)


class WatchStream:
    """Iterator of Poses from Client.watch(); close() stops following."""

    def __init__(self, client: Client, session_id: str, from_frame: Optional[int],
                 max_reconnects: int):
        self.session_id = session_id
        self.num_reconnects = 0
        self._client = client
        self._from_frame = from_frame
        self._last_index: Optional[int] = None
        self._max_reconnects = max_reconnects
        self._failures = 0
        self._redirects = 0
        self._closed = False
        self._call = None
        self._open()

    def _open(self) -> None:
        request = pb.WatchSessionRequest(session_id=self.session_id)
        # Resume after the last pose seen, so nothing is missed or repeated.
        start = self._from_frame if self._last_index is None else self._last_index + 1
        if start is not None:
            request.from_frame = start
        self._call = self._client._stub_for(self.session_id).WatchSession(
            request, metadata=self._client._metadata(self.session_id))

    def __iter__(self) -> Iterator[Pose]:
        return self

    def __enter__(self) -> "WatchStream":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._closed = True
        if self._call is not None:
            self._call.cancel()

    def __next__(self) -> Pose:
        while not self._closed:
            try:
                update = next(self._call)
            except StopIteration:  # the session was closed or evicted
                self._closed = True
                break
            except grpc.RpcError as e:
                error = VoError.from_rpc_error(e, "WatchSession")
                if self._closed:
                    break
                if (error.code == grpc.StatusCode.UNAVAILABLE and
                        self._client._follow_owner(self.session_id, error.owner,
                                                   self._redirects)):
                    self._redirects += 1
                elif error.code in RETRYABLE_CODES and self._failures < self._max_reconnects:
                    self._failures += 1
                    self.num_reconnects += 1
                    time.sleep(min(0.2 * 2 ** (self._failures - 1), 5.0))
                else:
                    self._closed = True
                    raise error from None
                self._open()
                continue
            self._failures = 0
            if self._last_index is not None and update.frame_index <= self._last_index:
                continue  # already seen before a reconnect
            self._last_index = update.frame_index
            return Pose.from_proto(update)
        raise StopIteration
