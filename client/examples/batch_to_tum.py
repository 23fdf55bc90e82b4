#!/usr/bin/python3
"""Streams a KITTI-layout folder through vo_server and writes a TUM trajectory.

    batch_to_tum.py HOST:PORT SEQUENCE_DIR OUT.tum [--token TOKEN] [--tls_ca CA.pem]
"""
import argparse
import os
import sys

import stereo_vo

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("target")
parser.add_argument("sequence")
parser.add_argument("output")
parser.add_argument("--token")
parser.add_argument("--tls_ca")
args = parser.parse_args()

sequence = stereo_vo.KittiSequence(args.sequence)  # calib.txt, times.txt, image_0/, image_1/
try:
    with stereo_vo.Client(args.target, token=args.token, tls_ca=args.tls_ca) as client:
        session = client.create_session(sequence.calibration, label=os.path.basename(args.sequence))
        stream = client.track(session, sequence)  # reconnects and resumes by itself
        poses = list(stream)
        client.close_session(session)
except stereo_vo.VoError as e:  # e.code, e.details: the server's reason
    sys.exit(f"batch_to_tum: {e}")
rejected = [p.frame_index for p in poses if not p.ok]  # per-frame errors: results, not failures
print(f"frames={stereo_vo.write_tum(args.output, poses)} rejected={rejected} "
      f"reconnects={stream.num_reconnects} distance_m={stereo_vo.path_length_m(poses):.6f}")
