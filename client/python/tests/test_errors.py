"""Errors are exceptions with the gRPC code and the server's message."""

import socket

import grpc
import pytest

import stereo_vo


def test_bad_calibration_raises_with_the_servers_message(client, sequence):
    bad = stereo_vo.Calibration(fx=0.0, fy=718.856, cx=607.19, cy=185.2, baseline_m=0.537,
                                width=1241, height=376)
    with pytest.raises(stereo_vo.InvalidArgumentError) as e:
        client.create_session(bad)
    assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT
    assert e.value.rpc == "CreateSession"
    assert "fx" in e.value.details, e.value.details
    assert e.value.details in str(e.value)
    with pytest.raises(stereo_vo.InvalidArgumentError) as e:
        client.create_session(stereo_vo.Calibration(718.856, 718.856, 607.19, 185.2, -0.5,
                                                    1241, 376))
    assert "baseline" in e.value.details, e.value.details


def test_unknown_session_is_not_found(client, sequence):
    unknown = "0123456789abcdef0123456789abcdef"
    with pytest.raises(stereo_vo.NotFoundError) as e:
        list(client.track(unknown, sequence.frames(0, 2)))
    assert e.value.code == grpc.StatusCode.NOT_FOUND and e.value.rpc == "Track"
    with pytest.raises(stereo_vo.NotFoundError):
        client.trajectory(unknown)
    with pytest.raises(stereo_vo.NotFoundError):
        list(client.watch(unknown, from_frame=0))
    session = client.create_session(sequence.calibration)
    client.close_session(session)
    with pytest.raises(stereo_vo.NotFoundError):
        client.close_session(session)


def test_no_server_is_unavailable(sequence):
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with stereo_vo.Client(f"127.0.0.1:{port}", timeout_s=5) as c:
        with pytest.raises(stereo_vo.UnavailableError) as e:
            c.create_session(sequence.calibration)
        assert e.value.code == grpc.StatusCode.UNAVAILABLE
        stream = c.track("0123456789abcdef0123456789abcdef", sequence.frames(0, 2),
                         max_reconnects=2, initial_backoff_s=0.05)
        with pytest.raises(stereo_vo.UnavailableError) as e:
            next(stream)
        assert "gave up after 2 failed reconnect attempts" in e.value.details
        assert stream.num_reconnects == 2
