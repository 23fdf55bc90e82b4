"""KITTI odometry folders (calib.txt, times.txt, image_0/, image_1/) and
trajectory files, for quick starts and tests."""

from __future__ import annotations

import os
from typing import Iterable, Iterator, List, Optional

from .types import Calibration, Frame, Pose


class KittiSequence:
    """A KITTI-layout folder: `calibration`, `timestamps_ns`, and frames with
    the PNG files as stored (the server decodes exactly the bytes an
    in-process `vo_client run` reads, so the poses are the same)."""

    def __init__(self, folder: str, camera: str = "gray"):
        self.folder = folder
        self.left_dir, self.right_dir = (("image_0", "image_1") if camera == "gray"
                                         else ("image_2", "image_3"))
        self.calibration = Calibration.from_kitti(os.path.join(folder, "calib.txt"),
                                                  camera=camera)
        with open(os.path.join(folder, "times.txt")) as f:
            # As the C++ reader rounds them: llround(t_s * 1e9).
            self.timestamps_ns: List[int] = [int(round(float(t) * 1e9)) for t in f.read().split()]
        names = sorted(n for n in os.listdir(os.path.join(folder, self.left_dir))
                       if n.endswith(".png"))
        if len(names) < len(self.timestamps_ns):
            raise ValueError(f"{folder}: {len(self.timestamps_ns)} timestamps but "
                             f"{len(names)} images in {self.left_dir}/")

    def __len__(self) -> int:
        return len(self.timestamps_ns)

    def frame(self, index: int) -> Frame:
        name = "%06d.png" % index
        with open(os.path.join(self.folder, self.left_dir, name), "rb") as f:
            left = f.read()
        with open(os.path.join(self.folder, self.right_dir, name), "rb") as f:
            right = f.read()
        return Frame(timestamp_ns=self.timestamps_ns[index], left=left, right=right, index=index)

    def frames(self, start: int = 0, stop: Optional[int] = None) -> Iterator[Frame]:
        """Frames start..stop-1, read lazily (one pair in memory at a time)."""
        for i in range(start, len(self) if stop is None else min(stop, len(self))):
            yield self.frame(i)

    def __iter__(self) -> Iterator[Frame]:
        return self.frames()


def write_tum(path: str, poses: Iterable[Pose]) -> int:
    """Writes "t tx ty tz qx qy qz qw" lines (TUM RGB-D format) for the poses
    that have one; returns how many."""
    n = 0
    with open(path, "w") as f:
        for pose in poses:
            if pose.ok:
                f.write(pose.tum_line() + "\n")
                n += 1
    return n


def write_kitti(path: str, poses: Iterable[Pose]) -> int:
    """Writes KITTI pose lines (row-major [R | t] of world_from_cam)."""
    n = 0
    with open(path, "w") as f:
        for pose in poses:
            if pose.ok:
                f.write(pose.kitti_line() + "\n")
                n += 1
    return n
