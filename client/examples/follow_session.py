#!/usr/bin/python3
"""Follows a live vo_server session and prints the distance it travels.

    follow_session.py HOST:PORT SESSION_ID [--token TOKEN] [--tls_ca CA.pem]

Prints "frame N: D m" per pose and "distance_m=D" when the session is closed.
"""
import argparse
import sys

import numpy as np
import stereo_vo

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("target")
parser.add_argument("session")
parser.add_argument("--token")
parser.add_argument("--tls_ca")
args = parser.parse_args()

distance_m, last = 0.0, None
try:
    with stereo_vo.Client(args.target, token=args.token, tls_ca=args.tls_ca) as client:
        for pose in client.watch(args.session, from_frame=0):  # stored poses, then live ones
            if pose.ok:  # a rejected frame has no pose; the session goes on
                distance_m += 0.0 if last is None else float(np.linalg.norm(pose.position - last))
                last = pose.position
                print(f"frame {pose.frame_index}: {distance_m:.3f} m", flush=True)
except stereo_vo.VoError as e:  # NotFoundError: no such session; UnavailableError: no server
    sys.exit(f"follow_session: {e}")
print(f"distance_m={distance_m:.6f}")
