#include "checkpoint_store.h"

#include <dirent.h>
#include <fcntl.h>
#include <glog/logging.h>
#include <google/protobuf/io/coded_stream.h>
#include <google/protobuf/io/zero_copy_stream_impl_lite.h>
#include <google/protobuf/util/delimited_message_util.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <optional>
#include <utility>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "checkpoint.pb.h"
#include "legacy_checkpoint_format.h"
#include "proto_conversion.h"

namespace vo::server {
namespace {

namespace v1 = ::vo::v1;
namespace pb = ::vo::server::checkpoint;

constexpr char kSessionFile[] = "session.pb";
constexpr char kTrajectoryFile[] = "trajectory.pb";
constexpr char kStateFile[] = "state.pb";
// A record far beyond any real one (the message is the only variable part)
// means a corrupt length, not a big frame.
constexpr int kMaxRecordBytes = 1 << 20;

absl::Status ErrnoError(absl::string_view what, const std::string& path) {
  return absl::InternalError(absl::StrCat(what, " ", path, ": ", std::strerror(errno)));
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

// Writes `data` to `path` through a temporary file and a rename, so a
// reader sees the old or the new file, never half of one.
absl::Status ReplaceFile(const std::string& path, absl::string_view data, bool sync) {
  const std::string tmp = path + ".tmp";
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
  if (fd < 0) return ErrnoError("cannot create", tmp);
  absl::Status s = WriteAll(fd, data, tmp);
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
  for (const char* name :
       {kSessionFile, kTrajectoryFile, kStateFile, legacy_checkpoint::kSessionFile,
        legacy_checkpoint::kTrajectoryFile, legacy_checkpoint::kStateFile}) {
    ::unlink(absl::StrCat(dir, "/", name).c_str());
    ::unlink(absl::StrCat(dir, "/", name, ".tmp").c_str());
  }
  const int64_t leases = LatestLeaseGeneration(dir);
  for (int64_t g = 1; g <= leases; ++g) ::unlink(LeasePath(dir, g).c_str());
  ::rmdir(dir.c_str());
}

void RemoveLegacyFiles(const std::string& dir) {
  for (const char* name : {legacy_checkpoint::kSessionFile, legacy_checkpoint::kTrajectoryFile,
                           legacy_checkpoint::kStateFile}) {
    ::unlink(absl::StrCat(dir, "/", name).c_str());
  }
}

bool FileExists(const std::string& path) {
  struct stat st;
  return ::stat(path.c_str(), &st) == 0;
}

// A file that may be missing: nullopt then, an error for anything else.
absl::StatusOr<std::optional<std::string>> ReadOptionalFile(const std::string& path) {
  absl::StatusOr<std::string> bytes = ReadFile(path);
  if (bytes.ok()) return std::optional<std::string>(*std::move(bytes));
  if (absl::IsNotFound(bytes.status())) return std::optional<std::string>();
  return bytes.status();
}

absl::Status WriteSessionRecord(const std::string& dir, const std::string& principal,
                                const v1::CreateSessionRequest& request) {
  pb::SessionRecord record;
  record.set_principal(principal);
  *record.mutable_request() = request;
  return ReplaceFile(absl::StrCat(dir, "/", kSessionFile), record.SerializeAsString(),
                     /*sync=*/true);
}

absl::Status WriteStateRecord(const std::string& dir, uint64_t frame_index,
                              const std::string& engine_state, bool sync) {
  pb::EngineStateRecord record;
  record.set_frame_index(frame_index);
  record.set_engine_state(engine_state);
  return ReplaceFile(absl::StrCat(dir, "/", kStateFile), record.SerializeAsString(), sync);
}

// What one session folder holds, in either format.
using Contents = legacy_checkpoint::Contents;

absl::StatusOr<Contents> ReadCurrentFormat(const std::string& dir) {
  absl::StatusOr<std::string> session = ReadFile(absl::StrCat(dir, "/", kSessionFile));
  if (!session.ok()) return session.status();
  pb::SessionRecord session_record;
  if (!session_record.ParseFromString(*session)) {
    return absl::DataLossError("session.pb is corrupt");
  }
  Contents out;
  out.principal = session_record.principal();
  out.request = std::move(*session_record.mutable_request());

  absl::StatusOr<std::optional<std::string>> state =
      ReadOptionalFile(absl::StrCat(dir, "/", kStateFile));
  if (!state.ok()) return state.status();
  if (state->has_value()) {
    pb::EngineStateRecord state_record;
    if (!state_record.ParseFromString(**state)) return absl::DataLossError("state.pb is corrupt");
    out.state_frame_index = state_record.frame_index();
    out.engine_state = std::move(*state_record.mutable_engine_state());
  }
  absl::StatusOr<std::optional<std::string>> trajectory =
      ReadOptionalFile(absl::StrCat(dir, "/", kTrajectoryFile));
  if (!trajectory.ok()) return trajectory.status();
  if (trajectory->has_value() && out.state_frame_index.has_value()) {
    absl::string_view t = **trajectory;
    TrajectoryEntry entry;
    // Records past the state (or cut short) are dropped: see the header.
    while (DecodeTrajectoryEntry(&t, &entry) && entry.frame_index <= *out.state_frame_index) {
      out.trajectory.push_back(entry);
    }
  }
  return out;
}

absl::StatusOr<Contents> ReadLegacyFormat(const std::string& dir) {
  absl::StatusOr<std::string> session =
      ReadFile(absl::StrCat(dir, "/", legacy_checkpoint::kSessionFile));
  if (!session.ok()) return session.status();
  absl::StatusOr<std::optional<std::string>> state =
      ReadOptionalFile(absl::StrCat(dir, "/", legacy_checkpoint::kStateFile));
  if (!state.ok()) return state.status();
  absl::StatusOr<std::optional<std::string>> trajectory =
      ReadOptionalFile(absl::StrCat(dir, "/", legacy_checkpoint::kTrajectoryFile));
  if (!trajectory.ok()) return trajectory.status();
  return legacy_checkpoint::Parse(*session, state->has_value() ? &**state : nullptr,
                                  trajectory->has_value() ? &**trajectory : nullptr);
}

// Writes `contents` as the current format: the trajectory without a torn
// tail (appending continues there), then the state, then session.pb last,
// whose presence says the folder is complete in this format. Only then are
// the files of an older format removed.
absl::Status WriteCurrentFormat(const std::string& dir, const Contents& contents) {
  std::string trajectory;
  for (const TrajectoryEntry& e : contents.trajectory) trajectory += EncodeTrajectoryEntry(e);
  if (absl::Status s =
          ReplaceFile(absl::StrCat(dir, "/", kTrajectoryFile), trajectory, /*sync=*/true);
      !s.ok()) {
    return s;
  }
  if (contents.state_frame_index.has_value()) {
    if (absl::Status s = WriteStateRecord(dir, *contents.state_frame_index, contents.engine_state,
                                          /*sync=*/true);
        !s.ok()) {
      return s;
    }
  }
  if (absl::Status s = WriteSessionRecord(dir, contents.principal, contents.request); !s.ok()) {
    return s;
  }
  RemoveLegacyFiles(dir);
  SyncDir(dir);
  return absl::OkStatus();
}

}  // namespace

uint64_t RecordChecksum(absl::string_view data) {
  uint64_t h = 1469598103934665603ull;
  for (unsigned char c : data) {
    h ^= c;
    h *= 1099511628211ull;
  }
  return h;
}

std::string EncodeTrajectoryEntry(const TrajectoryEntry& entry) {
  pb::FrameRecord record;
  record.set_pose_update(PoseUpdateFromEntry(entry, /*replayed=*/false).SerializeAsString());
  record.set_checksum(RecordChecksum(record.pose_update()));
  std::string out;
  google::protobuf::io::StringOutputStream stream(&out);
  google::protobuf::util::SerializeDelimitedToZeroCopyStream(record, &stream);
  return out;
}

bool DecodeTrajectoryEntry(absl::string_view* data, TrajectoryEntry* entry) {
  google::protobuf::io::CodedInputStream in(reinterpret_cast<const uint8_t*>(data->data()),
                                            static_cast<int>(data->size()));
  uint32_t size = 0;
  if (!in.ReadVarint32(&size) || size > kMaxRecordBytes) return false;
  const size_t header = static_cast<size_t>(in.CurrentPosition());
  if (data->size() - header < size) return false;  // cut short
  pb::FrameRecord record;
  if (!record.ParseFromArray(data->data() + header, static_cast<int>(size))) return false;
  v1::PoseUpdate update;
  if (record.checksum() != RecordChecksum(record.pose_update()) ||
      !update.ParseFromString(record.pose_update())) {
    return false;
  }
  absl::StatusOr<TrajectoryEntry> decoded = EntryFromPoseUpdate(update);
  if (!decoded.ok()) return false;
  *entry = *std::move(decoded);
  data->remove_prefix(header + size);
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
  // Leased before anything else is written: a replica scanning the folder
  // meanwhile sees a live owner, not a session to adopt.
  if (leases_ != nullptr) {
    if (absl::Status s = leases_->Acquire(id, dir); !s.ok()) return s;
  }
  if (absl::Status s = WriteSessionRecord(dir, principal, request); !s.ok()) return s;

  auto files = std::make_shared<OpenFiles>();
  const std::string path = absl::StrCat(dir, "/", kTrajectoryFile);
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
  // Only the lease holder writes: a replica that stalled past its lease
  // must not append to a trajectory its successor is extending.
  if (leases_ != nullptr && !leases_->Holds(id)) {
    return absl::FailedPreconditionError("this replica no longer holds the session's lease");
  }
  const std::string dir = SessionDir(id);
  const absl::Time now = absl::Now();
  const bool sync = now - files->last_sync >= fsync_interval_;
  if (absl::Status s = WriteAll(files->trajectory_fd, EncodeTrajectoryEntry(entry),
                                absl::StrCat(dir, "/", kTrajectoryFile));
      !s.ok()) {
    return s;
  }
  if (sync) ::fdatasync(files->trajectory_fd);
  if (absl::Status s = WriteStateRecord(dir, entry.frame_index, engine_state, sync); !s.ok()) {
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
  if (leases_ != nullptr) {
    // Lost to another replica: the folder is its session now.
    if (!leases_->Holds(id)) {
      leases_->Forget(id);
      return;
    }
    leases_->Forget(id);
  }
  RemoveTree(SessionDir(id));
  SyncDir(dir_);
}

void CheckpointStore::ForgetSession(const std::string& id) {
  std::lock_guard<std::mutex> lock(mu_);
  if (auto it = open_.find(id); it != open_.end()) {
    std::lock_guard<std::mutex> files_lock(it->second->mu);
    it->second->removed = true;
    open_.erase(it);
  }
  if (leases_ != nullptr) leases_->Release(id);
}

absl::StatusOr<CheckpointStore::StoredSession> CheckpointStore::Adopt(const std::string& id) {
  if (!IsSessionId(id) || !FileExists(SessionDir(id))) {
    return absl::NotFoundError(absl::StrCat("no checkpoint of session '", id, "'"));
  }
  if (leases_ != nullptr) {
    if (absl::Status s = leases_->Acquire(id, SessionDir(id)); !s.ok()) return s;
  }
  absl::StatusOr<StoredSession> stored = LoadSession(id);
  if (!stored.ok()) {
    if (leases_ != nullptr) leases_->Release(id);
    return absl::DataLossError(
        absl::StrCat("checkpoint ", SessionDir(id), ": ", stored.status().message()));
  }
  return stored;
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
    if (leases_ != nullptr) {
      absl::Status leased = leases_->Acquire(id, SessionDir(id));
      // Another live replica's session: not ours to continue.
      if (absl::IsUnavailable(leased)) continue;
      if (!leased.ok()) {
        out.push_back(leased);
        continue;
      }
    }
    absl::StatusOr<StoredSession> stored = LoadSession(id);
    if (!stored.ok()) {
      stored = absl::DataLossError(
          absl::StrCat("checkpoint ", SessionDir(id), ": ", stored.status().message()));
    }
    out.push_back(std::move(stored));
  }
  return out;
}

absl::StatusOr<CheckpointStore::StoredSession> CheckpointStore::LoadSession(const std::string& id) {
  const std::string dir = SessionDir(id);
  // session.pb is written last: without it the folder is the older format
  // (or a migration that did not finish, which starts again from it).
  const bool current = FileExists(absl::StrCat(dir, "/", kSessionFile));
  absl::StatusOr<Contents> contents = current ? ReadCurrentFormat(dir) : ReadLegacyFormat(dir);
  if (!contents.ok()) return contents.status();
  if (contents->state_frame_index.has_value() &&
      (contents->trajectory.empty() ||
       contents->trajectory.back().frame_index != *contents->state_frame_index)) {
    return absl::DataLossError("the trajectory does not reach the frame of the engine state");
  }
  if (absl::Status s = WriteCurrentFormat(dir, *contents); !s.ok()) return s;
  if (!current) LOG(INFO) << "checkpoint " << dir << " rewritten from the older binary format";
  auto files = std::make_shared<OpenFiles>();
  const std::string path = absl::StrCat(dir, "/", kTrajectoryFile);
  files->trajectory_fd = ::open(path.c_str(), O_WRONLY | O_APPEND | O_CLOEXEC);
  if (files->trajectory_fd < 0) return ErrnoError("cannot open", path);
  {
    std::lock_guard<std::mutex> lock(mu_);
    open_[id] = std::move(files);
  }
  StoredSession stored;
  stored.id = id;
  stored.principal = std::move(contents->principal);
  stored.request = std::move(contents->request);
  stored.trajectory = std::move(contents->trajectory);
  stored.engine_state = std::move(contents->engine_state);
  return stored;
}

}  // namespace vo::server
