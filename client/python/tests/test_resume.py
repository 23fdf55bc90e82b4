"""A link cut by a proxy mid-stream: track() reconnects and resends, the
server replays what it had, and no frame is processed twice."""

import threading
import time

import stereo_vo
from conftest import CuttingProxy, assert_poses_match_run


def wait_for_processed(client, session, count, timeout_s=30):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        info = client.session_info(session)
        if info.frames_processed >= count:
            return info.frames_processed
        time.sleep(0.02)
    raise AssertionError(f"the server processed {info.frames_processed} frames, not {count}")


def test_a_cut_link_resumes_and_nothing_is_processed_twice(server, client, sequence,
                                                           reference_run):
    proxy = CuttingProxy(server.port)
    try:
        with stereo_vo.Client(proxy.address) as through_proxy:
            session = through_proxy.create_session(sequence.calibration, label="pytest resume")
            stream = through_proxy.track(session, sequence, window=4)
            poses, cuts = [], 0
            for pose in stream:
                poses.append(pose)
                if pose.frame_index == 10:
                    # The answers from here on are lost, as on a dead link,
                    # while the frames already sent (11..14: window 4) reach
                    # the server and are processed. Then the link is cut.
                    proxy.hold()
                    wait_for_processed(client, session, 15)  # direct, not via the proxy
                    cuts = proxy.cut()
            assert cuts >= 1
            assert stream.num_reconnects >= 1
            assert proxy.accepted >= 2  # the client came back on a new connection
            assert_poses_match_run(poses, reference_run[1])
            replayed = [p.frame_index for p in poses if p.replayed]
            # Frame 14 was sent only after the answer to 10 was taken, so its
            # answer was certainly lost: it (at least) comes back replayed.
            assert 14 in replayed and set(replayed) <= set(range(11, 15)), replayed
            assert stream.num_replayed == len(replayed)
            info = client.session_info(session)
            assert info.frames_processed == 30, "a frame was processed twice or not at all"
            assert info.frames_replayed == len(replayed)
            assert info.frames_rejected == 0
            client.close_session(session)
    finally:
        proxy.close()


def wait_until(condition, what, timeout_s=30):
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, what
        time.sleep(0.02)


def test_a_watcher_whose_link_is_cut_resumes_without_gaps(server, client, sequence):
    proxy = CuttingProxy(server.port)
    try:
        session = client.create_session(sequence.calibration, label="pytest watch resume")
        list(client.track(session, sequence.frames(0, 12)))
        with stereo_vo.Client(proxy.address) as through_proxy:
            watch = through_proxy.watch(session, from_frame=0)
            got = [next(watch) for _ in range(6)]
            follower = threading.Thread(target=lambda: got.extend(watch))
            follower.start()
            wait_until(lambda: len(got) == 12, "the watcher did not get the stored poses")
            assert proxy.cut() >= 1
            wait_until(lambda: watch.num_reconnects >= 1, "the watcher did not reconnect")
            list(client.track(session, sequence.frames(12, 20)))
            wait_until(lambda: len(got) == 20, "the watcher did not get the live poses")
            client.close_session(session)  # the watch ends
            follower.join(30)
        assert [p.frame_index for p in got] == list(range(20))
        assert proxy.accepted >= 2
    finally:
        proxy.close()
