"""track() against a real vo_server gives the poses of the in-process run."""

import os

import numpy as np

import stereo_vo
from conftest import assert_poses_match_run


def test_track_gives_the_poses_of_vo_client_run(client, sequence, reference_run, work_dir):
    run_text, run_rows = reference_run
    session = client.create_session(sequence.calibration, label="pytest track")
    assert len(session.id) == 32 and session.calibration == sequence.calibration
    assert session.resolved_options.features.HasField("fast_threshold")
    stream = client.track(session, sequence)
    poses = list(stream)
    assert_poses_match_run(poses, run_rows)
    assert [p.state for p in poses[:2]] == ["INITIALIZING", "TRACKING"]
    assert stream.num_reconnects == 0 and stream.num_replayed == 0
    assert all(not p.replayed for p in poses)
    assert [p.timestamp_ns for p in poses] == sequence.timestamps_ns

    # Printed as the C++ client prints them: the same bytes as run's file.
    kitti = os.path.join(work_dir, "poses.txt")
    assert stereo_vo.write_kitti(kitti, poses) == 30
    with open(kitti) as f:
        assert f.read() == run_text
    # The TUM lines are those the server writes for the session.
    assert "".join(p.tum_line() + "\n" for p in poses) == client.trajectory_text(session, "tum")
    assert client.trajectory_text(session, "kitti") == run_text

    # The stored trajectory is the streamed one, bit for bit.
    stored = client.trajectory(session)
    assert [p.frame_index for p in stored] == list(range(30))
    for a, b in zip(stored, poses):
        assert np.array_equal(a.world_from_cam, b.world_from_cam)
        assert a.message.world_from_cam == b.message.world_from_cam
    # Chained motions give the accumulated pose.
    chained = np.eye(4)
    for p in poses[1:]:
        chained = chained @ p.prev_from_curr
    assert np.allclose(chained, poses[-1].world_from_cam, atol=1e-9)
    assert 20.0 < stereo_vo.path_length_m(poses) < 30.0

    info = client.session_info(session)
    assert (info.frames_processed, info.frames_replayed, info.frames_rejected) == (30, 0, 0)
    assert info.label == "pytest track"
    final = client.close_session(session)
    assert final.frames_processed == 30
    assert client.session_info(session) is None


def test_world_from_cam0_moves_the_world(client, sequence):
    world_from_cam0 = np.eye(4)
    world_from_cam0[:3, 3] = [100.0, -2.0, 5.0]
    session = client.create_session(sequence.calibration, world_from_cam0=world_from_cam0)
    poses = list(client.track(session, sequence.frames(0, 3)))
    np.testing.assert_allclose(poses[0].world_from_cam, world_from_cam0, atol=1e-12)
    assert poses[2].position[2] > 5.5  # forward from z = 5
    client.close_session(session)


def test_per_frame_errors_are_results_and_the_stream_goes_on(client, sequence):
    session = client.create_session(sequence.calibration)
    frames = [sequence.frame(i) for i in range(4)]
    frames[2].timestamp_ns = frames[1].timestamp_ns  # does not increase
    half = stereo_vo.Frame(frames[3].timestamp_ns, np.zeros((10, 20), np.uint8),
                           np.zeros((10, 20), np.uint8), index=3)
    frames[3] = half  # wrong size
    frames.append(sequence.frame(4))
    stream = client.track(session, frames)
    poses = list(stream)
    assert [p.frame_index for p in poses] == [0, 1, 2, 3, 4]
    assert [p.ok for p in poses] == [True, True, False, False, True]
    assert poses[2].error.code.name == "FAILED_PRECONDITION"
    assert poses[3].error.code.name == "INVALID_ARGUMENT"
    assert "20x10" in poses[3].error.message and "1241x376" in poses[3].error.message
    assert poses[3].world_from_cam is None
    assert stream.num_frame_errors == 2
    info = client.close_session(session)
    assert (info.frames_processed, info.frames_rejected) == (3, 2)


def test_calibration_from_kitti(sequence):
    c = stereo_vo.Calibration.from_kitti(os.path.join(sequence.folder, "calib.txt"))
    assert (c.width, c.height) == (1241, 376)
    assert c.fx == 718.856 and c.cx == 607.1928 and c.cy == 185.2157
    assert abs(c.baseline_m - 386.1448 / 718.856) < 1e-15
    assert len(sequence) == 30


def test_a_frame_source_that_fails_ends_the_stream_after_the_frames_before_it(client, sequence):
    session = client.create_session(sequence.calibration)

    def frames():
        yield from sequence.frames(0, 3)
        raise OSError("camera unplugged")

    stream = client.track(session, frames())
    got = []
    try:
        for pose in stream:
            got.append(pose.frame_index)
        raise AssertionError("no error")
    except OSError as e:
        assert str(e) == "camera unplugged"
    assert got == [0, 1, 2]
    # The session is still there; a new stream goes on from frame 3.
    more = list(client.track(session, sequence.frames(3, 5)))
    assert [p.frame_index for p in more] == [3, 4] and all(p.ok for p in more)
    assert client.close_session(session).frames_processed == 5
