#include "checkpoint_store.h"

#include <dirent.h>
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <optional>
#include <type_traits>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"

namespace vo::server {
namespace {

constexpr uint32_t kRecordMagic = 0x52544f56;   // "VOTR"
constexpr uint32_t kSessionMagic = 0x53534f56;  // "VOSS"
constexpr uint32_t kStateMagic = 0x54534f56;    // "VOST" + index, then the engine's bytes
// A record far beyond any real one (the message is the only variable part)
// means a corrupt length, not a big frame.
constexpr uint32_t kMaxRecordBytes = 1 << 20;

absl::Status ErrnoError(absl::string_view what, const std::string& path) {
  return absl::InternalError(absl::StrCat(what, " ", path, ": ", std::strerror(errno)));
}

// FNV-1a: enough to tell a torn or flipped record from a good one.
uint64_t Checksum(absl::string_view data) {
  uint64_t h = 1469598103934665603ull;
  for (unsigned char c : data) {
    h ^= c;
    h *= 1099511628211ull;
  }
  return h;
}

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

absl::Status WriteAll(int fd, absl::string_view data, const std::string& path) {
  while (!data.empty()) {
    const ssize_t n = ::write(fd, data.data(), data.size());
    if (n < 0) {
      if (errno == EINTR) continue;
      return ErrnoError("cannot write", path);
    }
    data.remove_prefix(static_cast<size_t>(n));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::string> ReadFile(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    if (errno == ENOENT) return absl::NotFoundError(absl::StrCat(path, " does not exist"));
    return ErrnoError("cannot open", path);
  }
  std::string out;
  char buf[1 << 16];
  for (;;) {
    const ssize_t n = ::read(fd, buf, sizeof(buf));
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      ::close(fd);
      return ErrnoError("cannot read", path);
    }
    if (n == 0) break;
    out.append(buf, static_cast<size_t>(n));
  }
  ::close(fd);
  return out;
}

// Writes `head` then `data` to `path` through a temporary file and a
// rename, so a reader sees the old or the new file, never half of one.
absl::Status ReplaceFile(const std::string& path, absl::string_view data, bool sync,
                         absl::string_view head = {}) {
  const std::string tmp = path + ".tmp";
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
  if (fd < 0) return ErrnoError("cannot create", tmp);
  absl::Status s = WriteAll(fd, head, tmp);
  if (s.ok()) s = WriteAll(fd, data, tmp);
  if (s.ok() && sync && ::fdatasync(fd) != 0) s = ErrnoError("cannot sync", tmp);
  ::close(fd);
  if (s.ok() && ::rename(tmp.c_str(), path.c_str()) != 0) s = ErrnoError("cannot rename", tmp);
  return s;
}

void SyncDir(const std::string& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return;
  ::fsync(fd);
  ::close(fd);
}

// Session ids are lowercase hex, optionally with a replica tag and '-'
// ("<tag>-<hex>", session_registry.h); anything else in the folder is not
// ours, and never becomes part of a path. No '/', '.', or leading '-'.
bool IsSessionId(absl::string_view name) {
  if (name.empty() || name.size() > 64 || name.front() == '-') return false;
  for (char c : name) {
    if (c == '-') continue;
    if (!absl::ascii_isxdigit(c) || absl::ascii_isupper(c)) return false;
  }
  return true;
}

void RemoveTree(const std::string& dir) {
  for (const char* name : {"session.bin", "trajectory.bin", "state.bin", "state.bin.tmp"}) {
    ::unlink(absl::StrCat(dir, "/", name).c_str());
  }
  ::rmdir(dir.c_str());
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
  Put(&record, Checksum(payload));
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
  if (checksum != Checksum(payload)) return false;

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

struct CheckpointStore::OpenFiles {
  std::mutex mu;         // one writer at a time, and no write after removal
  bool removed = false;  // guarded by mu
  int trajectory_fd = -1;
  absl::Time last_sync = absl::InfinitePast();
  ~OpenFiles() {
    if (trajectory_fd >= 0) ::close(trajectory_fd);
  }
};

CheckpointStore::CheckpointStore(std::string dir, absl::Duration fsync_interval)
    : dir_(std::move(dir)), fsync_interval_(fsync_interval) {}

CheckpointStore::~CheckpointStore() {
  std::lock_guard<std::mutex> lock(mu_);
  for (auto& [id, files] : open_) {
    std::lock_guard<std::mutex> files_lock(files->mu);
    if (files->trajectory_fd >= 0) ::fsync(files->trajectory_fd);
  }
}

absl::StatusOr<std::unique_ptr<CheckpointStore>> CheckpointStore::Open(
    const std::string& dir, absl::Duration fsync_interval) {
  if (dir.empty()) return absl::InvalidArgumentError("checkpoint folder is empty");
  if (::mkdir(dir.c_str(), 0700) != 0 && errno != EEXIST) {
    return ErrnoError("cannot create checkpoint folder", dir);
  }
  struct stat st;
  if (::stat(dir.c_str(), &st) != 0 || !S_ISDIR(st.st_mode)) {
    return absl::InvalidArgumentError(absl::StrCat(dir, " is not a folder"));
  }
  if (::access(dir.c_str(), W_OK) != 0) return ErrnoError("cannot write to", dir);
  return std::unique_ptr<CheckpointStore>(new CheckpointStore(dir, fsync_interval));
}

std::string CheckpointStore::SessionDir(const std::string& id) const {
  return absl::StrCat(dir_, "/", id);
}

absl::Status CheckpointStore::AddSession(const std::string& id, const std::string& principal,
                                         const v1::CreateSessionRequest& request) {
  if (!IsSessionId(id)) return absl::InvalidArgumentError("bad session id for a checkpoint");
  const std::string dir = SessionDir(id);
  if (::mkdir(dir.c_str(), 0700) != 0 && errno != EEXIST) return ErrnoError("cannot create", dir);
  std::string data;
  Put(&data, kSessionMagic);
  Put(&data, static_cast<uint32_t>(principal.size()));
  data.append(principal);
  data.append(request.SerializeAsString());
  if (absl::Status s = ReplaceFile(dir + "/session.bin", data, /*sync=*/true); !s.ok()) return s;

  auto files = std::make_shared<OpenFiles>();
  const std::string path = dir + "/trajectory.bin";
  files->trajectory_fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0600);
  if (files->trajectory_fd < 0) return ErrnoError("cannot open", path);
  SyncDir(dir);
  SyncDir(dir_);
  std::lock_guard<std::mutex> lock(mu_);
  open_[id] = std::move(files);
  return absl::OkStatus();
}

absl::Status CheckpointStore::SaveFrame(const std::string& id, const TrajectoryEntry& entry,
                                        const std::string& engine_state) {
  std::shared_ptr<OpenFiles> files;
  {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = open_.find(id);
    if (it == open_.end()) return absl::NotFoundError("session has no checkpoint");
    files = it->second;
  }
  std::lock_guard<std::mutex> files_lock(files->mu);
  if (files->removed) return absl::NotFoundError("session checkpoint was removed");
  const std::string dir = SessionDir(id);
  const absl::Time now = absl::Now();
  const bool sync = now - files->last_sync >= fsync_interval_;
  if (absl::Status s =
          WriteAll(files->trajectory_fd, EncodeTrajectoryEntry(entry), dir + "/trajectory.bin");
      !s.ok()) {
    return s;
  }
  if (sync) ::fdatasync(files->trajectory_fd);
  std::string head;
  Put(&head, kStateMagic);
  Put(&head, entry.frame_index);
  if (absl::Status s = ReplaceFile(dir + "/state.bin", engine_state, sync, head); !s.ok()) {
    return s;
  }
  if (sync) {
    SyncDir(dir);
    files->last_sync = now;
  }
  return absl::OkStatus();
}

void CheckpointStore::RemoveSession(const std::string& id) {
  if (!IsSessionId(id)) return;
  std::shared_ptr<OpenFiles> files;
  {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = open_.find(id);
    if (it != open_.end()) {
      files = it->second;
      open_.erase(it);
    }
  }
  if (files != nullptr) {
    std::lock_guard<std::mutex> files_lock(files->mu);
    files->removed = true;
  }
  RemoveTree(SessionDir(id));
  SyncDir(dir_);
}

std::vector<absl::StatusOr<CheckpointStore::StoredSession>> CheckpointStore::LoadAll() {
  std::vector<std::string> ids;
  if (DIR* d = ::opendir(dir_.c_str())) {
    while (const dirent* e = ::readdir(d)) {
      if (IsSessionId(e->d_name)) ids.emplace_back(e->d_name);
    }
    ::closedir(d);
  }
  std::sort(ids.begin(), ids.end());

  std::vector<absl::StatusOr<StoredSession>> out;
  for (const std::string& id : ids) {
    const std::string dir = SessionDir(id);
    auto fail = [&](absl::string_view why) {
      return absl::DataLossError(absl::StrCat("checkpoint ", dir, ": ", why));
    };
    absl::StatusOr<std::string> session_file = ReadFile(dir + "/session.bin");
    if (!session_file.ok()) {
      out.push_back(fail(session_file.status().message()));
      continue;
    }
    StoredSession stored;
    stored.id = id;
    absl::string_view in = *session_file;
    uint32_t magic = 0, principal_size = 0;
    if (!Get(&in, &magic) || magic != kSessionMagic || !Get(&in, &principal_size) ||
        in.size() < principal_size) {
      out.push_back(fail("session.bin is corrupt"));
      continue;
    }
    stored.principal = std::string(in.substr(0, principal_size));
    in.remove_prefix(principal_size);
    if (!stored.request.ParseFromArray(in.data(), static_cast<int>(in.size()))) {
      out.push_back(fail("session.bin holds no CreateSessionRequest"));
      continue;
    }

    std::optional<uint64_t> last_index;
    absl::StatusOr<std::string> state_file = ReadFile(dir + "/state.bin");
    if (state_file.ok()) {
      absl::string_view s = *state_file;
      uint64_t index = 0;
      if (!Get(&s, &magic) || magic != kStateMagic || !Get(&s, &index)) {
        out.push_back(fail("state.bin is corrupt"));
        continue;
      }
      last_index = index;
      stored.engine_state = std::string(s);
    } else if (!absl::IsNotFound(state_file.status())) {
      out.push_back(fail(state_file.status().message()));
      continue;
    }

    absl::StatusOr<std::string> trajectory_file = ReadFile(dir + "/trajectory.bin");
    if (trajectory_file.ok()) {
      absl::string_view t = *trajectory_file;
      TrajectoryEntry entry;
      // Records past the state (or cut short) are dropped: see the header.
      while (last_index.has_value() && DecodeTrajectoryEntry(&t, &entry) &&
             entry.frame_index <= *last_index) {
        stored.trajectory.push_back(entry);
      }
    }
    if (last_index.has_value() &&
        (stored.trajectory.empty() || stored.trajectory.back().frame_index != *last_index)) {
      out.push_back(fail("trajectory.bin does not reach the frame of state.bin"));
      continue;
    }

    // Continue appending where the file is valid: cut off a torn tail.
    std::string valid;
    for (const TrajectoryEntry& e : stored.trajectory) valid += EncodeTrajectoryEntry(e);
    if (absl::Status s = ReplaceFile(dir + "/trajectory.bin", valid, /*sync=*/true); !s.ok()) {
      out.push_back(fail(s.message()));
      continue;
    }
    auto files = std::make_shared<OpenFiles>();
    const std::string path = dir + "/trajectory.bin";
    files->trajectory_fd = ::open(path.c_str(), O_WRONLY | O_APPEND | O_CLOEXEC);
    if (files->trajectory_fd < 0) {
      out.push_back(fail(std::strerror(errno)));
      continue;
    }
    {
      std::lock_guard<std::mutex> lock(mu_);
      open_[id] = std::move(files);
    }
    out.push_back(std::move(stored));
  }
  return out;
}

}  // namespace vo::server
