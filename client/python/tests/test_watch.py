"""watch() started late gets every pose in order; trajectory() agrees."""

import threading

import numpy as np

import stereo_vo


def test_watch_started_late_gets_every_pose_in_order(client, sequence):
    session = client.create_session(sequence.calibration, label="pytest watch")
    tracked = []
    ten_done = threading.Event()
    go_on = threading.Event()

    def frames():
        for frame in sequence:
            if frame.index == 15:
                ten_done.set()
                go_on.wait(30)  # the watchers start with 15 frames sent
            yield frame

    def track():
        for pose in client.track(session, frames(), window=1):
            tracked.append(pose)

    tracker = threading.Thread(target=track)
    tracker.start()
    assert ten_done.wait(30)
    history = client.watch(session, from_frame=0)  # stored poses first, then live
    processed_before = client.session_info(session).frames_processed
    live = client.watch(session)  # only what comes after this call
    late = client.watch(session, from_frame=12)
    go_on.set()
    tracker.join(120)
    assert len(tracked) == 30
    client.close_session(session)  # ends the watchers with OK

    all_poses = list(history)
    assert [p.frame_index for p in all_poses] == list(range(30))
    for w, t in zip(all_poses, tracked):
        assert np.array_equal(w.world_from_cam, t.world_from_cam)
        assert w.timestamp_ns == t.timestamp_ns
    # History is sent as replays; the rest live.
    assert all(p.replayed for p in all_poses[:10])
    assert not any(p.replayed for p in all_poses[16:])
    live_indices = [p.frame_index for p in live]
    assert live_indices and live_indices == list(range(live_indices[0], 30))
    assert live_indices[0] >= processed_before  # nothing stored before the call
    assert [p.frame_index for p in late] == list(range(12, 30))


def test_trajectory_and_watch_of_a_finished_session(client, sequence):
    session = client.create_session(sequence.calibration)
    tracked = list(client.track(session, sequence.frames(0, 8)))
    with client.watch(session, from_frame=5) as w:
        first = [next(w) for _ in range(3)]
    assert [p.frame_index for p in first] == [5, 6, 7]
    assert all(p.replayed for p in first)
    stored = client.trajectory(session)
    assert [p.frame_index for p in stored] == list(range(8))
    assert stereo_vo.path_length_m(stored) == stereo_vo.path_length_m(tracked) > 4.0
    client.close_session(session)
