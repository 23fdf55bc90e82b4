#ifndef VO_SERVER_SRC_LEGACY_CHECKPOINT_FORMAT_H_
#define VO_SERVER_SRC_LEGACY_CHECKPOINT_FORMAT_H_

// The checkpoint folder as servers wrote it before the protobuf records
// (session.bin, trajectory.bin, state.bin: fixed binary layouts in this
// machine's byte order). Only read, so that sessions checkpointed by an
// older server continue after an upgrade; CheckpointStore::LoadAll rewrites
// such a folder in the current format.

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "types.h"
#include "vo/v1/visual_odometry.pb.h"

namespace vo::server::legacy_checkpoint {

inline constexpr char kSessionFile[] = "session.bin";
inline constexpr char kTrajectoryFile[] = "trajectory.bin";
inline constexpr char kStateFile[] = "state.bin";

struct Contents {
  std::string principal;
  vo::v1::CreateSessionRequest request;
  std::optional<uint64_t> state_frame_index;  // unset: no frame was processed
  std::string engine_state;
  // The records up to state_frame_index; later or damaged ones are dropped.
  std::vector<TrajectoryEntry> trajectory;
};

// The session from its files' bytes (null: that file does not exist).
// DataLoss naming the corrupt file; the caller adds the folder.
absl::StatusOr<Contents> Parse(const std::string& session_bin, const std::string* state_bin,
                               const std::string* trajectory_bin);

// One trajectory.bin record as the last binary-format server wrote it; for
// tests of the reader.
std::string EncodeTrajectoryEntry(const TrajectoryEntry& entry);
// Decodes one record from the front of `*data` and removes it from the view;
// false when the record is incomplete or its checksum fails. Records of
// still older servers (without the self-calibration estimates) read with
// those at zero.
bool DecodeTrajectoryEntry(absl::string_view* data, TrajectoryEntry* entry);

}  // namespace vo::server::legacy_checkpoint

#endif  // VO_SERVER_SRC_LEGACY_CHECKPOINT_FORMAT_H_
