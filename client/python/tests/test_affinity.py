"""Two replicas: calls about a session sent to the wrong one follow its
x-vo-owner redirect, as vo_client does."""

import os
import socket

import stereo_vo
from conftest import Server


def free_ports(n):
    sockets = [socket.socket() for _ in range(n)]
    for s in sockets:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in sockets]
    for s in sockets:
        s.close()
    return ports


def test_calls_to_the_wrong_replica_follow_the_owner(work_dir, sequence):
    addresses = [f"127.0.0.1:{p}" for p in free_ports(2)]
    peers = "--peer_addresses=" + ",".join(addresses)
    replicas = [Server(os.path.join(work_dir, f"replica{i}"),
                       ["--listen=" + a, "--advertise_address=" + a, peers])
                for i, a in enumerate(addresses)]
    try:
        owner, other = replicas
        with stereo_vo.Client(owner.address) as a, stereo_vo.Client(other.address) as b:
            session = a.create_session(sequence.calibration)
            assert "-" in session.id  # "<owner tag>-<32 hex>"
            stream = b.track(session, sequence.frames(0, 5))
            poses = list(stream)
            assert [p.frame_index for p in poses] == list(range(5)) and all(p.ok for p in poses)
            assert stream.num_redirects == 1 and stream.num_reconnects == 0
            assert len(b.trajectory(session)) == 5
            with stereo_vo.Client(other.address) as c:  # a fresh client: redirected at once
                with c.watch(session, from_frame=0) as watch:
                    assert [next(watch).frame_index for _ in range(5)] == list(range(5))
                assert c.close_session(session).frames_processed == 5
            assert b.list_sessions() == [] and a.list_sessions() == []
    finally:
        for r in replicas:
            r.stop()
