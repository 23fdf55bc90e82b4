#include "legacy_checkpoint_format.h"

#include <cmath>
#include <cstring>
#include <type_traits>

#include "absl/status/status.h"
#include "checkpoint_store.h"

namespace vo::server::legacy_checkpoint {
namespace {

constexpr uint32_t kRecordMagic = 0x52544f56;   // "VOTR"
constexpr uint32_t kSessionMagic = 0x53534f56;  // "VOSS"
constexpr uint32_t kStateMagic = 0x54534f56;    // "VOST" + index, then the engine's bytes
// A record far beyond any real one (the message is the only variable part)
// means a corrupt length, not a big frame.
constexpr uint32_t kMaxRecordBytes = 1 << 20;

template <typename T>
void Put(std::string* out, const T& v) {
  static_assert(std::is_trivially_copyable_v<T>);
  out->append(reinterpret_cast<const char*>(&v), sizeof(T));
}

template <typename T>
bool Get(absl::string_view* in, T* v) {
  if (in->size() < sizeof(T)) return false;
  std::memcpy(v, in->data(), sizeof(T));
  in->remove_prefix(sizeof(T));
  return true;
}

void PutRigid(std::string* out, const Rigid3d& r) {
  for (double v : {r.rotation.w(), r.rotation.x(), r.rotation.y(), r.rotation.z(),
                   r.translation.x(), r.translation.y(), r.translation.z()}) {
    Put(out, v);
  }
}

bool GetRigid(absl::string_view* in, Rigid3d* r) {
  double v[7];
  for (double& x : v) {
    if (!Get(in, &x)) return false;
  }
  // Members set directly: the constructor's normalisation would change the
  // last bits and a replayed pose would differ from the original answer.
  r->rotation = Eigen::Quaterniond(v[0], v[1], v[2], v[3]);
  r->translation = Eigen::Vector3d(v[4], v[5], v[6]);
  return r->IsFinite();
}

}  // namespace

std::string EncodeTrajectoryEntry(const TrajectoryEntry& e) {
  std::string payload;
  const TrackResult& r = e.result;
  Put(&payload, e.frame_index);
  Put(&payload, r.timestamp_ns);
  Put(&payload, static_cast<int32_t>(r.state));
  PutRigid(&payload, r.prev_from_curr);
  PutRigid(&payload, r.world_from_cam);
  for (int32_t v : {r.num_features, r.num_stereo_matches, r.num_temporal_matches, r.num_inliers}) {
    Put(&payload, v);
  }
  Put(&payload, r.reprojection_rmse_px);
  Put(&payload, static_cast<uint8_t>(r.is_keyframe));
  Put(&payload, static_cast<uint32_t>(r.message.size()));
  payload.append(r.message);
  const StageTimings& t = r.timings;
  for (double v : {t.pyramid_ms, t.detect_ms, t.stereo_ms, t.temporal_ms, t.motion_ms, t.total_ms,
                   e.timings.queue_ms, e.timings.decode_ms, e.timings.total_ms}) {
    Put(&payload, v);
  }
  Put(&payload, r.disparity_offset_px);
  Put(&payload, r.radial_k1);
  std::string record;
  Put(&record, kRecordMagic);
  Put(&record, static_cast<uint32_t>(payload.size()));
  record.append(payload);
  Put(&record, RecordChecksum(payload));
  return record;
}

bool DecodeTrajectoryEntry(absl::string_view* data, TrajectoryEntry* e) {
  absl::string_view in = *data;
  uint32_t magic = 0, size = 0;
  if (!Get(&in, &magic) || magic != kRecordMagic || !Get(&in, &size) || size > kMaxRecordBytes ||
      in.size() < size + sizeof(uint64_t)) {
    return false;
  }
  absl::string_view payload = in.substr(0, size);
  in.remove_prefix(size);
  uint64_t checksum = 0;
  Get(&in, &checksum);
  if (checksum != RecordChecksum(payload)) return false;

  TrackResult& r = e->result;
  int32_t state = 0;
  int32_t counts[4];
  uint8_t keyframe = 0;
  uint32_t message_size = 0;
  if (!Get(&payload, &e->frame_index) || !Get(&payload, &r.timestamp_ns) ||
      !Get(&payload, &state) || state < 0 || state > 2 || !GetRigid(&payload, &r.prev_from_curr) ||
      !GetRigid(&payload, &r.world_from_cam)) {
    return false;
  }
  for (int32_t& c : counts) {
    if (!Get(&payload, &c)) return false;
  }
  if (!Get(&payload, &r.reprojection_rmse_px) || !Get(&payload, &keyframe) ||
      !Get(&payload, &message_size) || payload.size() < message_size) {
    return false;
  }
  r.state = static_cast<TrackingState>(state);
  r.num_features = counts[0];
  r.num_stereo_matches = counts[1];
  r.num_temporal_matches = counts[2];
  r.num_inliers = counts[3];
  r.is_keyframe = keyframe != 0;
  r.message = std::string(payload.substr(0, message_size));
  payload.remove_prefix(message_size);
  StageTimings& t = r.timings;
  for (double* v :
       {&t.pyramid_ms, &t.detect_ms, &t.stereo_ms, &t.temporal_ms, &t.motion_ms, &t.total_ms,
        &e->timings.queue_ms, &e->timings.decode_ms, &e->timings.total_ms}) {
    if (!Get(&payload, v)) return false;
  }
  // Records written before the self-calibration end here (offset 0), and
  // those written before the radial estimate after the offset (k1 0).
  r.disparity_offset_px = 0.0;
  r.radial_k1 = 0.0;
  if (!payload.empty() && !Get(&payload, &r.disparity_offset_px)) return false;
  if (!payload.empty() && !Get(&payload, &r.radial_k1)) return false;
  if (!payload.empty() || !std::isfinite(r.disparity_offset_px) || !std::isfinite(r.radial_k1)) {
    return false;
  }
  *data = in;
  return true;
}

absl::StatusOr<Contents> Parse(const std::string& session_bin, const std::string* state_bin,
                               const std::string* trajectory_bin) {
  Contents out;
  absl::string_view in = session_bin;
  uint32_t magic = 0, principal_size = 0;
  if (!Get(&in, &magic) || magic != kSessionMagic || !Get(&in, &principal_size) ||
      in.size() < principal_size) {
    return absl::DataLossError("session.bin is corrupt");
  }
  out.principal = std::string(in.substr(0, principal_size));
  in.remove_prefix(principal_size);
  if (!out.request.ParseFromArray(in.data(), static_cast<int>(in.size()))) {
    return absl::DataLossError("session.bin holds no CreateSessionRequest");
  }
  if (state_bin != nullptr) {
    absl::string_view s = *state_bin;
    uint64_t index = 0;
    if (!Get(&s, &magic) || magic != kStateMagic || !Get(&s, &index)) {
      return absl::DataLossError("state.bin is corrupt");
    }
    out.state_frame_index = index;
    out.engine_state = std::string(s);
  }
  if (trajectory_bin != nullptr && out.state_frame_index.has_value()) {
    absl::string_view t = *trajectory_bin;
    TrajectoryEntry entry;
    while (legacy_checkpoint::DecodeTrajectoryEntry(&t, &entry) &&
           entry.frame_index <= *out.state_frame_index) {
      out.trajectory.push_back(entry);
    }
  }
  return out;
}

}  // namespace vo::server::legacy_checkpoint
