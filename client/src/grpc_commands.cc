// vo_client watch / sessions / health: small gRPC commands around
// VoServiceClient.

#include <cstdint>
#include <iostream>
#include <memory>
#include <optional>
#include <string>

#include "absl/flags/flag.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "commands.h"
#include "flags.h"
#include "grpc_flags.h"
#include "vo/client/grpc_conversion.h"
#include "vo/client/json.h"
#include "vo/client/report.h"
#include "vo/client/vo_service_client.h"
#include "vo/core/trajectory_io.h"

namespace vo::client {
namespace {

std::string StateName(vo::v1::TrackingState state) {
  switch (state) {
    case vo::v1::TRACKING_STATE_INITIALIZING:
      return "initializing";
    case vo::v1::TRACKING_STATE_TRACKING:
      return "tracking";
    case vo::v1::TRACKING_STATE_LOST:
      return "lost";
    default:
      break;
  }
  return "none";
}

}  // namespace

int RunWatchCommand() {
  constexpr absl::string_view kCommand = "watch";
  const std::string session = absl::GetFlag(FLAGS_session);
  if (absl::Status s = RequireFlag("session", session); !s.ok()) {
    return UsageError(kCommand, s.message());
  }
  absl::StatusOr<TrajectoryFormat> format = FormatFromFlags();
  if (!format.ok()) return UsageError(kCommand, format.status().message());
  const int64_t from = absl::GetFlag(FLAGS_from_frame);
  if (from < -1) return UsageError(kCommand, "--from_frame must be >= 0 (or -1: live only)");
  const int64_t max_poses = absl::GetFlag(FLAGS_max_poses);
  if (max_poses < 0) return UsageError(kCommand, "--max_poses must be >= 0");
  const bool json = absl::GetFlag(FLAGS_json);

  absl::StatusOr<ChannelOptions> channel = ChannelOptionsFromFlags();
  if (!channel.ok()) return UsageError(kCommand, channel.status().message());
  absl::StatusOr<std::unique_ptr<StatsCsvFile>> opened =
      StatsCsvFile::OpenIfWanted(absl::GetFlag(FLAGS_stats));
  if (!opened.ok()) return Failure(kCommand, opened.status());
  const std::unique_ptr<StatsCsvFile> stats = *std::move(opened);
  absl::Status stats_status;
  std::unique_ptr<VoServiceClient> client = VoServiceClient::Connect(*channel);
  Trajectory trajectory;
  int64_t num_poses = 0;
  int64_t num_replayed = 0;
  std::optional<uint64_t> first_index, last_index;
  absl::Status status = client->Watch(
      session, from >= 0 ? std::optional<uint64_t>(static_cast<uint64_t>(from)) : std::nullopt,
      [&](const vo::v1::PoseUpdate& update) {
        ++num_poses;
        if (update.replayed()) ++num_replayed;
        if (!first_index.has_value()) first_index = update.frame_index();
        last_index = update.frame_index();
        const vo::v1::Vector3& t = update.world_from_cam().translation();
        if (json) {
          JsonObject line;
          line.AddInt("frame", static_cast<int64_t>(update.frame_index()));
          line.AddInt("timestamp_ns", update.timestamp_ns());
          line.AddString("state", StateName(update.state()));
          line.AddDouble("tx", t.x());
          line.AddDouble("ty", t.y());
          line.AddDouble("tz", t.z());
          line.AddBool("replayed", update.replayed());
          std::cout << line.ToString() << "\n";
        } else {
          std::cout << absl::StrFormat("frame %6d  %-12s  t = (%9.3f, %9.3f, %9.3f) m%s\n",
                                       update.frame_index(), StateName(update.state()), t.x(),
                                       t.y(), t.z(), update.replayed() ? "  (history)" : "");
        }
        std::cout.flush();
        absl::StatusOr<Rigid3d> pose = wire::Rigid3FromProto(
            update.world_from_cam(), "world_from_cam", wire::Quaternion::kAsSent);
        if (pose.ok()) {
          trajectory.push_back(
              StampedPose{static_cast<double>(update.timestamp_ns()) * 1e-9, *pose});
        }
        if (stats != nullptr && stats_status.ok()) {
          if (absl::StatusOr<TrackResult> r = wire::TrackResultFromProto(update); r.ok()) {
            stats_status =
                stats->WriteRow(static_cast<int64_t>(update.frame_index()), *r,
                                update.server_timings().decode_ms(), r->timings.total_ms);
          }
        }
        return max_poses == 0 || num_poses < max_poses;
      });
  if (stats != nullptr && stats_status.ok()) stats_status = stats->Close();
  // A watch that fails after poses arrived (the server went away) still
  // writes them: they are the session's history up to there.
  const std::string output = absl::GetFlag(FLAGS_output);
  std::string kept;
  if (!output.empty() && (status.ok() || !trajectory.empty())) {
    absl::Status written = CreateParentFolder(output);
    if (written.ok()) written = WriteTrajectory(output, trajectory, *format);
    if (!written.ok()) return Failure(kCommand, written);
    std::cerr << absl::StrFormat("%-18s %s\n", "wrote", output);
    kept = absl::StrCat("; the ", trajectory.size(), " poses received are in ", output);
  }
  if (!status.ok()) {
    return Failure(kCommand, absl::Status(status.code(), absl::StrCat(status.message(), kept)));
  }
  if (!stats_status.ok()) return Failure(kCommand, stats_status);
  if (json) {
    JsonObject summary;
    summary.AddInt("frames", num_poses);
    summary.AddInt("replayed_frames", num_replayed);
    if (first_index.has_value()) {
      summary.AddInt("first_frame", static_cast<int64_t>(*first_index));
      summary.AddInt("last_frame", static_cast<int64_t>(*last_index));
    } else {
      summary.AddNull("first_frame");
      summary.AddNull("last_frame");
    }
    summary.AddString("session_id", session);
    PrintJsonLine(summary);
  } else {
    std::cerr << absl::StrFormat("%-18s %d poses\n", "watched", num_poses);
  }
  return kExitOk;
}

int RunSessionsCommand() {
  constexpr absl::string_view kCommand = "sessions";
  absl::StatusOr<ChannelOptions> channel = ChannelOptionsFromFlags();
  if (!channel.ok()) return UsageError(kCommand, channel.status().message());
  std::unique_ptr<VoServiceClient> client = VoServiceClient::Connect(*channel);
  absl::StatusOr<std::vector<vo::v1::SessionInfo>> sessions =
      client->ListSessions(RpcTimeoutFromFlags());
  if (!sessions.ok()) return Failure(kCommand, sessions.status());
  const bool json = absl::GetFlag(FLAGS_json);
  if (!json) {
    std::cout << absl::StrFormat("%-32s  %9s  %8s  %8s  %10s  %-12s  %7s  %8s  %s\n", "session",
                                 "processed", "replayed", "rejected", "last_frame", "state",
                                 "streams", "watchers", "label");
  }
  for (const vo::v1::SessionInfo& s : *sessions) {
    const std::string last =
        s.has_last_frame_index() ? absl::StrCat(s.last_frame_index()) : std::string("-");
    if (json) {
      JsonObject line;
      line.AddString("session_id", s.session_id());
      line.AddString("label", s.label());
      line.AddInt("frames_processed", static_cast<int64_t>(s.frames_processed()));
      line.AddInt("frames_replayed", static_cast<int64_t>(s.frames_replayed()));
      line.AddInt("frames_rejected", static_cast<int64_t>(s.frames_rejected()));
      if (s.has_last_frame_index()) {
        line.AddInt("last_frame_index", static_cast<int64_t>(s.last_frame_index()));
      } else {
        line.AddNull("last_frame_index");
      }
      line.AddString("state", StateName(s.state()));
      line.AddInt("track_streams", s.num_track_streams());
      line.AddInt("watchers", s.num_watchers());
      line.AddInt("create_time_unix_s", s.create_time().seconds());
      line.AddInt("last_activity_unix_s", s.last_activity_time().seconds());
      std::cout << line.ToString() << "\n";
    } else {
      std::cout << absl::StrFormat("%-32s  %9d  %8d  %8d  %10s  %-12s  %7d  %8d  %s\n",
                                   s.session_id(), s.frames_processed(), s.frames_replayed(),
                                   s.frames_rejected(), last, StateName(s.state()),
                                   s.num_track_streams(), s.num_watchers(), s.label());
    }
  }
  if (json) {
    JsonObject summary;
    summary.AddInt("sessions", static_cast<int64_t>(sessions->size()));
    PrintJsonLine(summary);
  }
  return kExitOk;
}

int RunHealthCommand() {
  constexpr absl::string_view kCommand = "health";
  absl::StatusOr<ChannelOptions> channel = ChannelOptionsFromFlags();
  if (!channel.ok()) return UsageError(kCommand, channel.status().message());
  std::unique_ptr<VoServiceClient> client = VoServiceClient::Connect(*channel);
  absl::StatusOr<std::string> status = client->CheckHealth("", RpcTimeoutFromFlags());
  if (!status.ok()) {
    return Failure(kCommand, absl::Status(status.status().code(),
                                          absl::StrCat(absl::GetFlag(FLAGS_server), ": ",
                                                       status.status().message())));
  }
  std::cout << *status << "\n";
  return *status == "SERVING" ? kExitOk : kExitFailure;
}

}  // namespace vo::client
