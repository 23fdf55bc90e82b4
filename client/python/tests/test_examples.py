"""The copy-paste examples in client/examples/ run against a real server and
print what they promise (the C++ one runs in tests/install/CheckInstall.cmake,
against the installed package)."""

import os
import re
import subprocess
import sys

import stereo_vo
from conftest import REPO, SEQUENCE, binary


def kitti_path_length(rows):
    import numpy as np
    positions = np.array([[r[3], r[7], r[11]] for r in rows])
    return float(np.sum(np.linalg.norm(np.diff(positions, axis=0), axis=1)))


def test_batch_example_writes_the_tum_file_of_vo_client_run(server, reference_run, work_dir):
    out = os.path.join(work_dir, "out.tum")
    result = subprocess.run([sys.executable, os.path.join(REPO, "client/examples/batch_to_tum.py"),
                             server.address, SEQUENCE, out], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
    m = re.fullmatch(r"frames=30 rejected=\[\] reconnects=0 distance_m=([0-9.]+)\n", result.stdout)
    assert m, result.stdout
    expected = kitti_path_length(reference_run[1])
    assert 20.0 < expected < 30.0
    assert abs(float(m.group(1)) - expected) <= 0.01 * expected
    run_tum = os.path.join(work_dir, "run.tum")
    subprocess.run([binary("VO_CLIENT_BINARY", "vo_client"), "run", "--sequence=" + SEQUENCE,
                    "--format=tum", "--output=" + run_tum], check=True, capture_output=True)
    with open(out) as a, open(run_tum) as b:
        assert a.read() == b.read()


def test_follow_example_prints_the_distance_of_a_live_session(client, sequence):
    session = client.create_session(sequence.calibration, label="followed")
    assert len(list(client.track(session, sequence.frames(0, 10)))) == 10
    follower = subprocess.Popen(
        [sys.executable, os.path.join(REPO, "client/examples/follow_session.py"), client.target,
         session.id], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # The follower has the stored poses; the rest arrive live.
        first = follower.stdout.readline()
        assert first.startswith("frame 0: 0.000 m"), first
        live = list(client.track(session, sequence.frames(10, 30)))
        assert [p.frame_index for p in live] == list(range(10, 30))
        expected = stereo_vo.path_length_m(client.trajectory(session))
        client.close_session(session)  # the follower's watch ends
        # Through the same buffered pipe as the first line (communicate()
        # would skip what readline() has buffered).
        out = follower.stdout.read()
        follower.wait(60)
        err = follower.stderr.read()
    finally:
        if follower.poll() is None:
            follower.kill()
    assert follower.returncode == 0, err
    lines = (first + out).splitlines()
    assert [int(re.match(r"frame (\d+): ", l).group(1)) for l in lines[:-1]] == list(range(30))
    m = re.fullmatch(r"distance_m=([0-9.]+)", lines[-1])
    assert m, out
    assert 20.0 < expected < 30.0
    assert abs(float(m.group(1)) - expected) <= 0.01 * expected


def test_follow_example_reports_an_unknown_session(server):
    result = subprocess.run([sys.executable, os.path.join(REPO, "client/examples/follow_session.py"),
                             server.address, "0123456789abcdef0123456789abcdef"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 1
    assert "NOT_FOUND" in result.stderr, result.stderr
