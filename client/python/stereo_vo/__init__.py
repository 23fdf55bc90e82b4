"""stereo_vo: Python client of the stereo visual odometry service (vo.v1).

    import stereo_vo
    seq = stereo_vo.KittiSequence("tests/data/kitti00_sample")
    with stereo_vo.Client("127.0.0.1:50051") as client:
        session = client.create_session(seq.calibration, label="my robot")
        for pose in client.track(session, seq):
            print(pose.frame_index, pose.position)   # world_from_cam[:3, 3], metres

See docs/CLIENTS.md for the conventions and what to do on each error.
"""

from ._proto import visual_odometry_pb2 as pb  # the raw vo.v1 messages
from .client import Client, TrackStream, WatchStream
from .kitti import KittiSequence, write_kitti, write_tum
from .types import (Calibration, Frame, FrameError, InvalidArgumentError, NotFoundError, Pose,
                    Session, UnauthenticatedError, UnavailableError, VoError, matrix_from_rigid3,
                    path_length_m, rigid3_from_matrix)

__version__ = "0.1.0"

__all__ = [
    "Calibration", "Client", "Frame", "FrameError", "InvalidArgumentError", "KittiSequence",
    "NotFoundError", "Pose", "Session", "TrackStream", "UnauthenticatedError",
    "UnavailableError", "VoError", "WatchStream", "matrix_from_rigid3", "path_length_m", "pb",
    "rigid3_from_matrix", "write_kitti", "write_tum",
]
