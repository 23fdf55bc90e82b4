// StereoOdometry::SaveState / RestoreState: the engine's frame-to-frame state
// as bytes, for checkpoints (vo_server --checkpoint_dir). Only what Track()
// reads is stored; the KLT pyramids are rebuilt from their base images, which
// gives the same pyramids bit for bit, so a restored engine continues exactly
// as the original would have.
#include <cmath>
#include <cstdint>
#include <opencv2/video/tracking.hpp>

#include "absl/strings/str_cat.h"
#include "byte_io.h"
#include "stereo_odometry_impl.h"

namespace vo {
namespace {

using internal::ByteReader;
using internal::ByteWriter;

constexpr uint32_t kMagic = 0x54534f56;  // "VOST"
// Version 2 added the disparity-offset estimate, version 3 the time of the
// last tracked frame, version 4 the radial-distortion estimate. Older states
// are still read: the estimates then start from the options' initial value
// (k1 from 0), and the last frame counts as tracked.
constexpr uint32_t kVersion = 4;
constexpr uint32_t kOldestVersion = 1;
// Bounds far beyond any real state, so that arithmetic on restored values
// cannot overflow (a hostile file could otherwise hold 1e308 m poses or an
// age of INT_MAX that the next frame increments).
constexpr double kMaxTranslationM = 1e7;
constexpr double kMaxPointM = 1e6;
constexpr float kMaxPixel = 1e6f;
constexpr int32_t kMaxAge = 1 << 30;
constexpr int64_t kMaxFrames = int64_t{1} << 60;

// What must match between the saving and the restoring engine: the state is
// meaningless under another image size or pipeline.
struct Fingerprint {
  int32_t width = 0, height = 0;
  int32_t matcher = 0, depth = 0, detector = 0;
  int32_t klt_window = 0, klt_levels = 0;

  static Fingerprint Of(const StereoRig& rig, const StereoOdometryOptions& o) {
    Fingerprint f;
    f.width = rig.image_size.width;
    f.height = rig.image_size.height;
    f.matcher = static_cast<int32_t>(o.temporal.matcher);
    f.depth = static_cast<int32_t>(o.depth);
    f.detector = static_cast<int32_t>(o.features.detector);
    f.klt_window = o.temporal.klt_window_px;
    f.klt_levels = o.temporal.klt_pyramid_levels;
    return f;
  }
  bool operator==(const Fingerprint& b) const {
    return width == b.width && height == b.height && matcher == b.matcher && depth == b.depth &&
           detector == b.detector && klt_window == b.klt_window && klt_levels == b.klt_levels;
  }
};

void PutRigid(ByteWriter* w, const Rigid3d& r) {
  w->Put(r.rotation.w());
  w->Put(r.rotation.x());
  w->Put(r.rotation.y());
  w->Put(r.rotation.z());
  for (int i = 0; i < 3; ++i) w->Put(r.translation[i]);
}

// Sets the members directly: the constructor would normalise the quaternion
// again and change its last bits.
bool GetRigid(ByteReader* r, Rigid3d* out) {
  double q[4], t[3];
  for (double& v : q) r->Get(&v);
  for (double& v : t) r->Get(&v);
  if (!r->ok()) return false;
  out->rotation = Eigen::Quaterniond(q[0], q[1], q[2], q[3]);
  out->translation = Eigen::Vector3d(t[0], t[1], t[2]);
  return out->IsFinite() && std::abs(out->rotation.norm() - 1.0) < 1e-6 &&
         out->translation.norm() <= kMaxTranslationM;
}

void PutPoints(ByteWriter* w, const std::vector<cv::Point2f>& points) {
  w->Put<uint64_t>(points.size());
  for (const cv::Point2f& p : points) {
    w->Put(p.x);
    w->Put(p.y);
  }
}

bool GetPoints(ByteReader* r, std::vector<cv::Point2f>* points) {
  uint64_t n = 0;
  if (!r->GetCount(2 * sizeof(float), &n)) return false;
  points->resize(n);
  for (cv::Point2f& p : *points) {
    r->Get(&p.x);
    r->Get(&p.y);
    if (!(std::abs(p.x) <= kMaxPixel) || !(std::abs(p.y) <= kMaxPixel)) return false;
  }
  return r->ok();
}

cv::Mat BaseImage(const std::vector<cv::Mat>& pyramid) {
  return pyramid.empty() ? cv::Mat() : pyramid[0];
}

}  // namespace

void StereoOdometry::Impl::SaveState(std::string* out) const {
  ByteWriter w(out);
  w.Put(kMagic);
  w.Put(kVersion);
  w.Put(Fingerprint::Of(rig_, options_));
  w.Put<uint8_t>(has_reference_);
  w.Put<uint8_t>(has_velocity_);
  PutRigid(&w, world_from_cam_);
  PutRigid(&w, velocity_prev_from_curr_);
  w.Put(velocity_dt_s_);
  w.Put(last_timestamp_ns_);
  w.Put(num_frames_);
  w.Put(calibration_.offset().value);
  w.Put(calibration_.offset().information);
  w.Put(calibration_.offset().weighted_sum);
  w.Put(last_tracked_timestamp_ns_);
  w.Put(calibration_.k1().value);
  w.Put(calibration_.k1().information);
  w.Put(calibration_.k1().weighted_sum);
  if (has_reference_) {
    const Reference& ref = reference_;
    w.Put(ref.timestamp_ns);
    PutRigid(&w, ref.world_from_cam);
    w.Put(ref.left_klt_median);
    w.Put(ref.right_klt_median);
    w.PutMat(BaseImage(ref.left_pyramid));
    w.PutMat(BaseImage(ref.right_pyramid));
    w.Put<uint64_t>(ref.features.size());
    for (const Feature& f : ref.features) {
      w.Put(f.left.x);
      w.Put(f.left.y);
      w.Put(f.right.x);
      w.Put(f.right.y);
      for (int i = 0; i < 3; ++i) w.Put(f.point_in_cam[i]);
      w.Put<int32_t>(f.age);
    }
    PutPoints(&w, ref.descriptors.left_points);
    PutPoints(&w, ref.descriptors.right_points);
    w.PutMat(ref.descriptors.left_descriptors);
    w.PutMat(ref.descriptors.right_descriptors);
    w.Put<uint64_t>(ref.descriptors.num_left_keypoints);
  }
}

namespace {

absl::Status Corrupt(absl::string_view what) {
  return absl::InvalidArgumentError(absl::StrCat("engine state is corrupt: ", what));
}

// Everything a state holds, read and checked before any of it replaces the
// engine's own.
struct SavedState {
  uint32_t version = 0;
  uint8_t has_reference = 0, has_velocity = 0;
  Rigid3d world_from_cam, velocity;
  double velocity_dt_s = 0;
  int64_t last_timestamp_ns = 0, num_frames = 0, last_tracked_timestamp_ns = 0;
  internal::ScalarEstimate offset, k1;
  internal::Reference reference;
  cv::Mat left, right;  // the reference's base images (empty: none stored)
};

absl::Status ReadHeader(ByteReader* r, const Fingerprint& expected, SavedState* s) {
  uint32_t magic = 0;
  if (!r->Get(&magic) || magic != kMagic) {
    return absl::InvalidArgumentError("not an engine state (bad magic number)");
  }
  if (!r->Get(&s->version) || s->version < kOldestVersion || s->version > kVersion) {
    return absl::InvalidArgumentError(absl::StrCat("engine state has version ", s->version,
                                                   ", this engine reads ", kOldestVersion, " to ",
                                                   kVersion));
  }
  Fingerprint saved;
  if (!r->Get(&saved)) return Corrupt("truncated header");
  if (!(saved == expected)) {
    return absl::InvalidArgumentError(
        absl::StrCat("engine state was saved for ", saved.width, "x", saved.height,
                     " images or other matcher/depth/detector/pyramid options than this engine's"));
  }
  return absl::OkStatus();
}

absl::Status ReadMotion(ByteReader* r, SavedState* s) {
  r->Get(&s->has_reference);
  r->Get(&s->has_velocity);
  if (!GetRigid(r, &s->world_from_cam) || !GetRigid(r, &s->velocity)) return Corrupt("pose");
  r->Get(&s->velocity_dt_s);
  r->Get(&s->last_timestamp_ns);
  r->Get(&s->num_frames);
  if (!r->ok() || s->has_reference > 1 || s->has_velocity > 1 || !(s->velocity_dt_s > 0.0) ||
      !(s->velocity_dt_s < 1e9) || s->num_frames < 0 || s->num_frames > kMaxFrames) {
    return Corrupt("counters");
  }
  return absl::OkStatus();
}

// One self-calibrated estimate: its value within +-max_abs, finite sums.
bool ReadEstimate(ByteReader* r, double max_abs, internal::ScalarEstimate* e) {
  r->Get(&e->value);
  r->Get(&e->information);
  r->Get(&e->weighted_sum);
  return r->ok() && std::abs(e->value) <= max_abs && e->information >= 0.0 &&
         e->information < 1e300 && std::isfinite(e->weighted_sum);
}

// The fields later versions added; older states start the estimates from
// the options' initial value (k1 from 0) and count the last frame as tracked.
absl::Status ReadVersionedFields(ByteReader* r, const SelfCalibrationOptions& sc, SavedState* s) {
  s->offset.value = sc.initial_disparity_offset_px;
  if (s->version >= 2 && !ReadEstimate(r, sc.max_disparity_offset_px, &s->offset)) {
    return Corrupt("disparity offset");
  }
  s->last_tracked_timestamp_ns = s->last_timestamp_ns;
  if (s->version >= 3 && !r->Get(&s->last_tracked_timestamp_ns)) {
    return Corrupt("last tracked time");
  }
  if (s->version >= 4 && !ReadEstimate(r, internal::kMaxRadialK1, &s->k1)) {
    return Corrupt("radial distortion");
  }
  return absl::OkStatus();
}

absl::Status ReadFeatures(ByteReader* r, std::vector<internal::Feature>* features) {
  uint64_t n = 0;
  if (!r->GetCount(4 * sizeof(float) + 3 * sizeof(double) + sizeof(int32_t), &n)) {
    return Corrupt("feature count");
  }
  features->resize(n);
  for (internal::Feature& f : *features) {
    int32_t age = 0;
    r->Get(&f.left.x);
    r->Get(&f.left.y);
    r->Get(&f.right.x);
    r->Get(&f.right.y);
    for (int i = 0; i < 3; ++i) r->Get(&f.point_in_cam[i]);
    r->Get(&age);
    f.age = age;
    // point_in_cam is NaN for descriptor features without depth: allowed.
    const bool point_ok =
        f.point_in_cam.array().isNaN().all() || f.point_in_cam.norm() <= kMaxPointM;
    if (!r->ok() || !(std::abs(f.left.x) <= kMaxPixel) || !(std::abs(f.left.y) <= kMaxPixel) ||
        !(std::abs(f.right.x) <= kMaxPixel) || !(std::abs(f.right.y) <= kMaxPixel) || age < 0 ||
        age > kMaxAge || !point_ok) {
      return Corrupt("feature");
    }
  }
  return absl::OkStatus();
}

absl::Status ReadDescriptors(ByteReader* r, internal::DescriptorFrame* d) {
  uint64_t num_left_keypoints = 0;
  if (!GetPoints(r, &d->left_points) || !GetPoints(r, &d->right_points) ||
      !r->GetMat(&d->left_descriptors) || !r->GetMat(&d->right_descriptors) ||
      !r->Get(&num_left_keypoints)) {
    return Corrupt("descriptors");
  }
  d->num_left_keypoints = num_left_keypoints;
  if (d->left_points.size() != d->right_points.size() ||
      (!d->left_descriptors.empty() &&
       static_cast<size_t>(d->left_descriptors.rows) != d->left_points.size()) ||
      (!d->right_descriptors.empty() &&
       static_cast<size_t>(d->right_descriptors.rows) != d->right_points.size())) {
    return Corrupt("descriptor counts");
  }
  return absl::OkStatus();
}

absl::Status ReadReference(ByteReader* r, const cv::Size& image_size, SavedState* s) {
  internal::Reference& ref = s->reference;
  r->Get(&ref.timestamp_ns);
  if (!GetRigid(r, &ref.world_from_cam)) return Corrupt("reference pose");
  r->Get(&ref.left_klt_median);
  r->Get(&ref.right_klt_median);
  for (double m : {ref.left_klt_median, ref.right_klt_median}) {
    if (!(m >= 0.0 && m <= 1024.0)) return Corrupt("reference grey level");
  }
  if (!r->GetMat(&s->left) || !r->GetMat(&s->right)) return Corrupt("reference images");
  for (const cv::Mat* m : {&s->left, &s->right}) {
    if (!m->empty() && (m->type() != CV_8UC1 || m->size() != image_size)) {
      return Corrupt("reference image size or type");
    }
  }
  if (absl::Status st = ReadFeatures(r, &ref.features); !st.ok()) return st;
  return ReadDescriptors(r, &ref.descriptors);
}

}  // namespace

absl::Status StereoOdometry::Impl::RestoreState(absl::string_view state) {
  ByteReader r(state);
  SavedState s;
  if (absl::Status st = ReadHeader(&r, Fingerprint::Of(rig_, options_), &s); !st.ok()) return st;
  if (absl::Status st = ReadMotion(&r, &s); !st.ok()) return st;
  if (absl::Status st = ReadVersionedFields(&r, options_.self_calibration, &s); !st.ok()) {
    return st;
  }
  if (s.has_reference) {
    if (absl::Status st = ReadReference(&r, rig_.image_size, &s); !st.ok()) return st;
    if (!s.left.empty()) BuildPyramid(s.left, &s.reference.left_pyramid);
    if (!s.right.empty()) BuildPyramid(s.right, &s.reference.right_pyramid);
  }
  if (!r.AtEnd()) return Corrupt("trailing or missing bytes");

  has_reference_ = s.has_reference;
  reference_ = std::move(s.reference);
  has_velocity_ = s.has_velocity;
  velocity_prev_from_curr_ = s.velocity;
  velocity_dt_s_ = s.velocity_dt_s;
  world_from_cam_ = s.world_from_cam;
  last_timestamp_ns_ = s.last_timestamp_ns;
  last_tracked_timestamp_ns_ = s.last_tracked_timestamp_ns;
  num_frames_ = s.num_frames;
  calibration_.Restore(s.offset, s.k1);
  return absl::OkStatus();
}

}  // namespace vo
