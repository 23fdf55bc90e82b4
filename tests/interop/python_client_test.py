#!/usr/bin/python3
"""Interop: a Python gRPC client (Debian's python3-grpcio, stubs generated
from proto/vo/v1/visual_odometry.proto) against a real vo_server.

It checks health, creates a session from the sequence's calib.txt, streams
10 frames as PNG on the bidirectional Track RPC, and compares the poses with
an in-process `vo_client run` on the same 10 frames. Exit 0 on success.

Run with /usr/bin/python3: the python3 first on PATH may lack grpc.
"""

import argparse
import math
import os
import shutil
import signal
import subprocess
import sys
import time

NUM_FRAMES = 10


def parse_args():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--server_binary", required=True)
    p.add_argument("--client_binary", required=True)
    p.add_argument("--stubs", required=True, help="folder with vo/v1/*_pb2*.py")
    p.add_argument("--sequence", required=True, help="KITTI-layout folder")
    p.add_argument("--work_dir", required=True)
    return p.parse_args()


def fail(message):
    print("FAIL: " + message, file=sys.stderr)
    sys.exit(1)


def check(condition, message):
    if not condition:
        fail(message)


def read_calibration(path):
    rows = {}
    with open(path) as f:
        for line in f:
            if ":" in line:
                key, values = line.split(":", 1)
                rows[key.strip()] = [float(v) for v in values.split()]
    p0, p1 = rows["P0"], rows["P1"]
    return dict(fx=p0[0], fy=p0[5], cx=p0[2], cy=p0[6], baseline_m=-p1[3] / p1[0])


def png_size(path):
    with open(path, "rb") as f:
        header = f.read(24)
    check(header[:8] == b"\x89PNG\r\n\x1a\n", path + " is not a PNG")
    return int.from_bytes(header[16:20], "big"), int.from_bytes(header[20:24], "big")


def make_subsequence(source, count, out):
    """The first `count` frames of `source` as their own sequence (for vo_client run)."""
    shutil.rmtree(out, ignore_errors=True)
    for camera in ("image_0", "image_1"):
        os.makedirs(os.path.join(out, camera))
        for i in range(count):
            name = "%06d.png" % i
            os.symlink(os.path.join(source, camera, name), os.path.join(out, camera, name))
    shutil.copy(os.path.join(source, "calib.txt"), out)
    with open(os.path.join(source, "times.txt")) as f:
        times = f.read().split()[:count]
    with open(os.path.join(out, "times.txt"), "w") as f:
        f.write("\n".join(times) + "\n")


def main():
    args = parse_args()
    sys.path.insert(0, args.stubs)
    import grpc  # noqa: E402
    from grpc_health.v1 import health_pb2, health_pb2_grpc  # noqa: E402
    from vo.v1 import visual_odometry_pb2 as pb  # noqa: E402
    from vo.v1 import visual_odometry_pb2_grpc as pb_grpc  # noqa: E402

    shutil.rmtree(args.work_dir, ignore_errors=True)
    os.makedirs(args.work_dir)
    port_file = os.path.join(args.work_dir, "port")
    log = open(os.path.join(args.work_dir, "server.log"), "w")
    server = subprocess.Popen(
        [args.server_binary, "--listen=127.0.0.1:0", "--port_file=" + port_file],
        stdout=log, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 30
        port = 0
        while time.monotonic() < deadline and server.poll() is None:
            if os.path.exists(port_file):
                text = open(port_file).read().strip()
                if text.isdigit():
                    port = int(text)
                    break
            time.sleep(0.02)
        check(port > 0, "vo_server did not write its port")
        channel = grpc.insecure_channel("127.0.0.1:%d" % port)
        grpc.channel_ready_future(channel).result(timeout=30)

        health = health_pb2_grpc.HealthStub(channel).Check(
            health_pb2.HealthCheckRequest(service="vo.v1.VisualOdometry"), timeout=10)
        check(health.status == health_pb2.HealthCheckResponse.SERVING,
              "health is %s, expected SERVING" % health.status)

        stub = pb_grpc.VisualOdometryStub(channel)
        width, height = png_size(os.path.join(args.sequence, "image_0", "000000.png"))
        calib = read_calibration(os.path.join(args.sequence, "calib.txt"))
        created = stub.CreateSession(pb.CreateSessionRequest(
            calibration=pb.Calibration(rectified=pb.RectifiedCalibration(
                width=width, height=height, **calib)),
            label="python interop"), timeout=30)
        session_id = created.session_id
        check(len(session_id) == 32 and all(c in "0123456789abcdef" for c in session_id),
              "session id %r is not 32 hex digits" % session_id)
        check(created.resolved_options.features.HasField("fast_threshold"),
              "resolved options are not filled in")

        with open(os.path.join(args.sequence, "times.txt")) as f:
            times_s = [float(t) for t in f.read().split()]

        def frames():
            for i in range(NUM_FRAMES):
                def image(camera):
                    path = os.path.join(args.sequence, camera, "%06d.png" % i)
                    with open(path, "rb") as f:
                        return pb.Image(encoding=pb.IMAGE_ENCODING_PNG, data=f.read())
                yield pb.Frame(session_id=session_id, frame_index=i,
                               timestamp_ns=int(round(times_s[i] * 1e9)),
                               left=image("image_0"), right=image("image_1"))

        updates = list(stub.Track(frames(), timeout=120))
        check(len(updates) == NUM_FRAMES, "got %d answers for %d frames" % (len(updates), NUM_FRAMES))
        for i, u in enumerate(updates):
            check(u.frame_index == i, "answer %d is for frame %d" % (i, u.frame_index))
            check(not u.HasField("error"), "frame %d: %s" % (i, u.error.message))
            check(not u.replayed, "frame %d replayed" % i)
            q = u.world_from_cam.rotation
            norm = math.sqrt(q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z)
            check(abs(norm - 1.0) < 1e-9, "frame %d: quaternion norm %.12f" % (i, norm))
        check(updates[0].state == pb.TRACKING_STATE_INITIALIZING, "frame 0 is not INITIALIZING")
        check(all(u.state == pb.TRACKING_STATE_TRACKING for u in updates[1:]),
              "frames 1..9 are not all TRACKING")
        z = [u.world_from_cam.translation.z for u in updates]
        check(all(b > a for a, b in zip(z, z[1:])), "the car does not move forward: %s" % z)
        check(5.0 < z[-1] < 10.0, "frame 9 is %.3f m ahead, expected 5..10 m" % z[-1])

        # The same frames in process: the poses agree to the printed precision.
        sub = os.path.join(args.work_dir, "first10")
        make_subsequence(args.sequence, NUM_FRAMES, sub)
        reference = os.path.join(args.work_dir, "run.txt")
        subprocess.run([args.client_binary, "run", "--sequence=" + sub, "--output=" + reference],
                       check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        with open(reference) as f:
            rows = [[float(v) for v in line.split()] for line in f if line.strip()]
        check(len(rows) == NUM_FRAMES, "vo_client run wrote %d poses" % len(rows))
        for i, (row, u) in enumerate(zip(rows, updates)):
            t = u.world_from_cam.translation
            for got, want in ((t.x, row[3]), (t.y, row[7]), (t.z, row[11])):
                check(abs(got - want) <= 1e-8 * max(1.0, abs(want)),
                      "frame %d: translation %.9e differs from run's %.9e" % (i, got, want))

        listed = stub.ListSessions(pb.ListSessionsRequest(), timeout=10).sessions
        mine = [s for s in listed if s.session_id == session_id]
        check(len(mine) == 1 and mine[0].frames_processed == NUM_FRAMES,
              "ListSessions does not show %d processed frames" % NUM_FRAMES)
        trajectory = stub.GetTrajectory(pb.GetTrajectoryRequest(
            session_id=session_id, text_format=pb.TRAJECTORY_FORMAT_TUM), timeout=10)
        check(len(trajectory.poses) == NUM_FRAMES, "GetTrajectory has %d poses" % len(trajectory.poses))
        check(len(trajectory.text.strip().split("\n")) == NUM_FRAMES, "TUM text has the wrong length")
        stub.CloseSession(pb.CloseSessionRequest(session_id=session_id), timeout=10)
        try:
            stub.CloseSession(pb.CloseSessionRequest(session_id=session_id), timeout=10)
            fail("closing twice did not fail")
        except grpc.RpcError as e:
            check(e.code() == grpc.StatusCode.NOT_FOUND, "second close: %s" % e.code())
        channel.close()

        server.send_signal(signal.SIGTERM)
        code = server.wait(timeout=30)
        check(code == 0, "vo_server exited with %d after SIGTERM" % code)
    finally:
        if server.poll() is None:
            server.kill()
            server.wait()
        log.close()
    print("OK: python interop, %d frames" % NUM_FRAMES)
    return 0


if __name__ == "__main__":
    sys.exit(main())
