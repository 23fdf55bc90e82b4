#ifndef VO_SERVER_SRC_CHECKPOINT_STORE_H_
#define VO_SERVER_SRC_CHECKPOINT_STORE_H_

#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/time/time.h"
#include "session_lease.h"
#include "types.h"
#include "vo/v1/visual_odometry.pb.h"

namespace vo::server {

// Sessions on disk (vo_server --checkpoint_dir), so that a server that was
// killed continues every session where it stopped. One folder per session:
//
//   session.pb     the principal and the CreateSessionRequest, written once
//   trajectory.pb  one checksummed record per processed frame, appended
//   state.pb       the engine state after the last stored frame and its
//                  index, replaced atomically (write, then rename) per frame
//
// The records are the messages of server/proto/checkpoint.proto. Folders
// in the binary format of older servers (*.bin, legacy_checkpoint_format.h)
// load too, and are rewritten in this format when loaded.
//
// The trajectory is appended before the state is replaced, so after a crash
// the trajectory holds every frame of the state and at most one more (dropped
// on load: the client resends that frame and the engine redoes it from the
// state, giving the same answer). A record cut by the crash fails its
// checksum and is dropped too.
//
// Writes go to the page cache at once (a killed process loses nothing); fsync
// is batched, at most once per `fsync_interval` per session, so a frame does
// not wait for the disk; a power cut loses at most that interval.
//
// Thread-safe; calls for one session come from its one draining thread.
class CheckpointStore {
 public:
  static absl::StatusOr<std::unique_ptr<CheckpointStore>> Open(const std::string& dir,
                                                               absl::Duration fsync_interval);
  ~CheckpointStore();

  absl::Status AddSession(const std::string& id, const std::string& principal,
                          const v1::CreateSessionRequest& request);
  // After each processed frame: `entry` and the engine state that follows it.
  absl::Status SaveFrame(const std::string& id, const TrajectoryEntry& entry,
                         const std::string& engine_state);
  // CloseSession or eviction: the session will not be continued.
  void RemoveSession(const std::string& id);

  struct StoredSession {
    std::string id;
    std::string principal;
    v1::CreateSessionRequest request;
    std::vector<TrajectoryEntry> trajectory;
    std::string engine_state;  // empty: no frame was processed yet
  };
  // Every session in the folder. A session whose files cannot be read is
  // reported as an error naming its folder (and left on disk for a human).
  // With leases, only sessions this replica can lease (new, released, run
  // out, or its own) are loaded; another live replica's are skipped.
  std::vector<absl::StatusOr<StoredSession>> LoadAll();
  // One session another replica ran (its process is gone): leases it and
  // loads it as LoadAll would. NOT_FOUND without a folder; UNAVAILABLE
  // while a live replica holds the lease; DATA_LOSS for unreadable files
  // or a corrupt lease.
  absl::StatusOr<StoredSession> Adopt(const std::string& id);
  // Drops the open files of a session this replica lost, leaving the folder.
  void ForgetSession(const std::string& id);

  // Shared folders (several replicas): every write needs the session's
  // lease in `leases` (not owned, outlives the store). Call before use.
  void EnableLeases(SessionLeases* leases) { leases_ = leases; }

  const std::string& dir() const { return dir_; }

 private:
  struct OpenFiles;
  CheckpointStore(std::string dir, absl::Duration fsync_interval);
  // Reads one folder (either format), leaves it in the current format with
  // any torn tail cut off, and opens its trajectory for appending.
  absl::StatusOr<StoredSession> LoadSession(const std::string& id);
  std::string SessionDir(const std::string& id) const;

  const std::string dir_;
  const absl::Duration fsync_interval_;
  SessionLeases* leases_ = nullptr;
  std::mutex mu_;
  // shared_ptr: a SaveFrame in progress keeps its files while RemoveSession
  // takes the session out of the map.
  std::map<std::string, std::shared_ptr<OpenFiles>> open_;
};

// One trajectory.pb record (a size-delimited checkpoint.FrameRecord),
// exposed for tests.
std::string EncodeTrajectoryEntry(const TrajectoryEntry& entry);
// Decodes one record from the front of `*data` and removes it from the view;
// false when the record is incomplete or its checksum fails.
bool DecodeTrajectoryEntry(absl::string_view* data, TrajectoryEntry* entry);

// FNV-1a 64: enough to tell a torn or flipped record from a good one.
uint64_t RecordChecksum(absl::string_view data);

}  // namespace vo::server

#endif  // VO_SERVER_SRC_CHECKPOINT_STORE_H_
