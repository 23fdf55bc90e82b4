"""Prints every session's trajectory (GetTrajectory, through the stereo_vo
package) as JSON with round-trip floats, or closes every session, for the
Foxglove test: the poses it receives must equal these.

Usage: trajectory.py TARGET {dump|close} [TOKEN_FILE]"""
import json
import sys

from stereo_vo import Client
from stereo_vo._proto import visual_odometry_pb2 as pb

_IDENTITY = pb.Quaternion(w=1.0)


def main() -> int:
    target, command = sys.argv[1], sys.argv[2]
    token = open(sys.argv[3]).read().strip() if len(sys.argv) > 3 else None
    with Client(target, token=token) as client:
        sessions = client.list_sessions()
        if command == "close":
            for s in sessions:
                client.close_session(s.session_id)
            print(json.dumps({"closed": len(sessions)}))
            return 0
        out = []
        for s in sessions:
            poses = []
            for p in client.trajectory(s.session_id):
                pose = p.message.world_from_cam
                r = pose.rotation if pose.HasField("rotation") else _IDENTITY
                t = pose.translation
                poses.append({"frame_index": p.frame_index, "timestamp_ns": p.timestamp_ns,
                              "t": [t.x, t.y, t.z], "q": [r.x, r.y, r.z, r.w]})
            out.append({"session_id": s.session_id, "poses": poses})
        print(json.dumps(out))  # json writes floats with repr: round-trip exact
    return 0


if __name__ == "__main__":
    sys.exit(main())
