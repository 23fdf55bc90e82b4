"""Value types of the stereo_vo client: calibration, frames, poses, errors.

Frames and units follow proto/vo/v1/visual_odometry.proto: the camera is x
right, y down, z forward; transforms are named target_from_source
(point_in_world = world_from_cam @ point_in_cam); translations are metres;
timestamps are int64 nanoseconds.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Optional, Sequence, Tuple, Union

import grpc
import numpy as np

from ._proto import visual_odometry_pb2 as pb

# Images: already encoded PNG/JPEG bytes (sent as they are, decoded by the
# server), or a 2-D uint8 array (sent as raw GRAY8).
ImageLike = Union[bytes, np.ndarray]


class VoError(Exception):
    """An RPC of the service failed. `code` is the grpc.StatusCode and
    `details` the server's message (e.g. "calibration: fx must be > 0")."""

    def __init__(self, code: grpc.StatusCode, details: str, rpc: str = "", owner: str = ""):
        self.code = code
        self.details = details
        self.rpc = rpc
        # With several replicas: the HOST:PORT that owns the session, when the
        # server named one (trailing metadata x-vo-owner).
        self.owner = owner
        where = f"{rpc}: " if rpc else ""
        super().__init__(f"{where}{code.name}: {details}")

    @staticmethod
    def from_rpc_error(error: grpc.RpcError, rpc: str = "") -> "VoError":
        code = error.code() if hasattr(error, "code") else grpc.StatusCode.UNKNOWN
        details = (error.details() if hasattr(error, "details") else None) or str(error)
        owner = ""
        if hasattr(error, "trailing_metadata"):
            for key, value in error.trailing_metadata() or ():
                if key == "x-vo-owner":
                    owner = value
        cls = _ERROR_CLASSES.get(code, VoError)
        return cls(code, details, rpc, owner)


class NotFoundError(VoError):
    """NOT_FOUND: the session is unknown, closed or was evicted when idle."""


class InvalidArgumentError(VoError):
    """INVALID_ARGUMENT: a malformed request (bad calibration, bad options)."""


class UnavailableError(VoError):
    """UNAVAILABLE: no server answered, it is draining, or reconnects ran out."""


class UnauthenticatedError(VoError):
    """UNAUTHENTICATED / PERMISSION_DENIED: missing, wrong or foreign token."""


_ERROR_CLASSES = {
    grpc.StatusCode.NOT_FOUND: NotFoundError,
    grpc.StatusCode.INVALID_ARGUMENT: InvalidArgumentError,
    grpc.StatusCode.UNAVAILABLE: UnavailableError,
    grpc.StatusCode.UNAUTHENTICATED: UnauthenticatedError,
    grpc.StatusCode.PERMISSION_DENIED: UnauthenticatedError,
}


def status_code(number: int) -> grpc.StatusCode:
    """The grpc.StatusCode of a google.rpc.Code number (FrameError.code)."""
    for code in grpc.StatusCode:
        if code.value[0] == number:
            return code
    return grpc.StatusCode.UNKNOWN


@dataclasses.dataclass(frozen=True)
class FrameError:
    """Why one frame was not tracked (PoseUpdate.error). The stream goes on."""
    code: grpc.StatusCode
    message: str


@dataclasses.dataclass(frozen=True)
class Calibration:
    """A rectified stereo pair (RectifiedCalibration): pixels and metres."""
    fx: float
    fy: float
    cx: float
    cy: float
    baseline_m: float
    width: int
    height: int

    @staticmethod
    def from_kitti(calib_txt: str, image_size: Optional[Tuple[int, int]] = None,
                   camera: str = "gray") -> "Calibration":
        """Reads a KITTI odometry calib.txt (P0/P1 for the grey pair, P2/P3
        for colour). calib.txt has no image size: pass (width, height), or it
        is read from image_0/000000.png (image_2/ for colour) next to it."""
        rows = {}
        with open(calib_txt) as f:
            for line in f:
                if ":" in line:
                    key, values = line.split(":", 1)
                    rows[key.strip()] = [float(v) for v in values.split()]
        left_key, right_key = ("P0", "P1") if camera == "gray" else ("P2", "P3")
        for key in (left_key, right_key):
            if len(rows.get(key, ())) != 12:
                raise ValueError(f"{calib_txt}: row '{key}:' needs 12 numbers")
        pl, pr = rows[left_key], rows[right_key]
        if pl[0] <= 0 or pr[0] <= 0:
            raise ValueError(f"{calib_txt}: '{left_key}:' and '{right_key}:' need fx > 0")
        # Grey: P1 = K [I | -b e_x]. Colour: both are offset from camera 0.
        baseline_m = -pr[3] / pr[0] if camera == "gray" else (pl[3] - pr[3]) / pl[0]
        if image_size is None:
            folder = "image_0" if camera == "gray" else "image_2"
            image_size = png_size(os.path.join(os.path.dirname(os.path.abspath(calib_txt)),
                                               folder, "000000.png"))
        return Calibration(fx=pl[0], fy=pl[5], cx=pl[2], cy=pl[6], baseline_m=baseline_m,
                           width=int(image_size[0]), height=int(image_size[1]))

    @staticmethod
    def from_proto(message: pb.RectifiedCalibration) -> "Calibration":
        return Calibration(message.fx, message.fy, message.cx, message.cy, message.baseline_m,
                           message.width, message.height)

    def to_proto(self) -> pb.Calibration:
        return pb.Calibration(rectified=pb.RectifiedCalibration(
            fx=self.fx, fy=self.fy, cx=self.cx, cy=self.cy, baseline_m=self.baseline_m,
            width=self.width, height=self.height))


def png_size(path: str) -> Tuple[int, int]:
    """(width, height) from a PNG header."""
    with open(path, "rb") as f:
        header = f.read(24)
    if header[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError(f"{path} is not a PNG file")
    return int.from_bytes(header[16:20], "big"), int.from_bytes(header[20:24], "big")


def _image_proto(image: ImageLike) -> pb.Image:
    if isinstance(image, np.ndarray):
        if image.dtype != np.uint8 or image.ndim != 2:
            raise ValueError(f"image arrays must be 2-D uint8 (grey), got {image.dtype} "
                             f"with shape {image.shape}")
        return pb.Image(encoding=pb.IMAGE_ENCODING_GRAY8, width=image.shape[1],
                        height=image.shape[0], data=np.ascontiguousarray(image).tobytes())
    data = bytes(image)
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return pb.Image(encoding=pb.IMAGE_ENCODING_PNG, data=data)
    if data[:3] == b"\xff\xd8\xff":
        return pb.Image(encoding=pb.IMAGE_ENCODING_JPEG, data=data)
    raise ValueError("image bytes are neither PNG nor JPEG; pass a uint8 array for raw grey")


@dataclasses.dataclass
class Frame:
    """One rectified stereo pair to track. `index` unset: the previous
    frame's index + 1 (the first: 0). Indices must increase; timestamps must
    increase within the session."""
    timestamp_ns: int
    left: ImageLike
    right: ImageLike
    index: Optional[int] = None
    # Optional client disparity of the left image: float32 pixels, H x W.
    disparity: Optional[np.ndarray] = None

    def to_proto(self, session_id: str, index: int) -> pb.Frame:
        frame = pb.Frame(session_id=session_id, frame_index=index,
                         timestamp_ns=int(self.timestamp_ns),
                         left=_image_proto(self.left), right=_image_proto(self.right))
        if self.disparity is not None:
            d = np.ascontiguousarray(self.disparity, dtype="<f4")
            frame.disparity.CopyFrom(pb.DisparityMap(width=d.shape[1], height=d.shape[0],
                                                     data=d.tobytes()))
        return frame


def matrix_from_rigid3(rigid: pb.Rigid3) -> np.ndarray:
    """The 4x4 homogeneous matrix of a Rigid3 (target_from_source).

    Uses the same products, in the same order, as Eigen's
    Quaternion::toRotationMatrix, so the matrix is bit for bit the one the
    C++ side writes (vo_client run's KITTI file)."""
    q = rigid.rotation if rigid.HasField("rotation") else pb.Quaternion(w=1.0)
    w, x, y, z = q.w, q.x, q.y, q.z
    tx, ty, tz = 2.0 * x, 2.0 * y, 2.0 * z
    twx, twy, twz = tx * w, ty * w, tz * w
    txx, txy, txz = tx * x, ty * x, tz * x
    tyy, tyz, tzz = ty * y, tz * y, tz * z
    t = rigid.translation
    return np.array([
        [1.0 - (tyy + tzz), txy - twz, txz + twy, t.x],
        [txy + twz, 1.0 - (txx + tzz), tyz - twx, t.y],
        [txz - twy, tyz + twx, 1.0 - (txx + tyy), t.z],
        [0.0, 0.0, 0.0, 1.0]])


def rigid3_from_matrix(m: np.ndarray) -> pb.Rigid3:
    """A Rigid3 from a 4x4 (or 3x4) matrix with a rotation block."""
    r = np.asarray(m, dtype=float)[:3, :3]
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    if trace > 0:
        s = 2.0 * np.sqrt(1.0 + trace)
        q = (0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s)
    else:
        i = int(np.argmax([r[0, 0], r[1, 1], r[2, 2]]))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
        v = [0.0, 0.0, 0.0]
        v[i] = 0.25 * s
        v[j] = (r[j, i] + r[i, j]) / s
        v[k] = (r[k, i] + r[i, k]) / s
        q = ((r[k, j] - r[j, k]) / s, v[0], v[1], v[2])
    t = np.asarray(m, dtype=float)[:3, 3]
    return pb.Rigid3(rotation=pb.Quaternion(w=q[0], x=q[1], y=q[2], z=q[3]),
                     translation=pb.Vector3(x=t[0], y=t[1], z=t[2]))


@dataclasses.dataclass(frozen=True)
class Pose:
    """The answer for one frame (a PoseUpdate).

    world_from_cam: 4x4 float64, maps points of the left camera at this frame
    into the session's world (the left camera at its first frame, unless
    world_from_cam0 moved it); metres. None when the frame was rejected
    (`error` set). `message` is the raw vo.v1.PoseUpdate."""
    frame_index: int
    timestamp_ns: int
    state: str  # "INITIALIZING", "TRACKING", "LOST" (or "" when rejected)
    world_from_cam: Optional[np.ndarray]
    prev_from_curr: Optional[np.ndarray]
    replayed: bool
    error: Optional[FrameError]
    message: pb.PoseUpdate

    @property
    def ok(self) -> bool:
        return self.error is None

    @property
    def position(self) -> np.ndarray:
        """The camera's position in the world, metres (world_from_cam's t)."""
        if self.world_from_cam is None:
            raise ValueError(f"frame {self.frame_index} has no pose: {self.error}")
        return self.world_from_cam[:3, 3]

    @staticmethod
    def from_proto(update: pb.PoseUpdate) -> "Pose":
        if update.HasField("error"):
            return Pose(update.frame_index, update.timestamp_ns, "", None, None, update.replayed,
                        FrameError(status_code(update.error.code), update.error.message), update)
        state = pb.TrackingState.Name(update.state).replace("TRACKING_STATE_", "")
        return Pose(update.frame_index, update.timestamp_ns, state,
                    matrix_from_rigid3(update.world_from_cam),
                    matrix_from_rigid3(update.prev_from_curr), update.replayed, None, update)

    def kitti_line(self) -> str:
        """12 numbers, row-major [R | t] of world_from_cam, as vo_client writes them."""
        if self.world_from_cam is None:
            raise ValueError(f"frame {self.frame_index} has no pose: {self.error}")
        return " ".join("%.9e" % v for v in self.world_from_cam[:3, :].ravel())

    def tum_line(self) -> str:
        """"t tx ty tz qx qy qz qw" (t in seconds), as the server writes TUM."""
        r = self.message.world_from_cam.rotation
        t = self.message.world_from_cam.translation
        return "%.9f %.9e %.9e %.9e %.9e %.9e %.9e %.9e" % (
            self.timestamp_ns * 1e-9, t.x, t.y, t.z, r.x, r.y, r.z, r.w)


@dataclasses.dataclass(frozen=True)
class Session:
    """A session on the server (CreateSessionResponse). `id` is its access
    token: anyone who knows it can use the session."""
    id: str
    calibration: Calibration  # the rectified calibration the engine runs on
    limits: pb.ServerLimits
    resolved_options: pb.OdometryOptions  # every field set
    message: pb.CreateSessionResponse

    def __str__(self) -> str:
        return self.id


def path_length_m(poses: Sequence[Pose]) -> float:
    """Distance travelled along the poses that have one, metres."""
    positions = [p.position for p in poses if p.ok]
    if len(positions) < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(np.array(positions), axis=0), axis=1)))
