// vo_client watch / sessions / health: small gRPC commands around
// VoServiceClient.

#include "grpc_commands.h"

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

// One stdout line per watched pose: JSON or a fixed-width row.
void PrintPoseUpdate(const vo::v1::PoseUpdate& update, bool json) {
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
                                 update.frame_index(), StateName(update.state()), t.x(), t.y(),
                                 t.z(), update.replayed() ? "  (history)" : "");
  }
  std::cout.flush();
}

// What a watch has received so far.
struct WatchedPoses {
  Trajectory trajectory;
  int64_t num_poses = 0;
  int64_t num_replayed = 0;
  std::optional<uint64_t> first_index, last_index;
  StatsCsvFile* stats = nullptr;  // not owned; null: no CSV
  absl::Status stats_status;

  void Add(const vo::v1::PoseUpdate& update) {
    ++num_poses;
    if (update.replayed()) ++num_replayed;
    if (!first_index.has_value()) first_index = update.frame_index();
    last_index = update.frame_index();
    absl::StatusOr<Rigid3d> pose =
        wire::Rigid3FromProto(update.world_from_cam(), "world_from_cam", wire::Quaternion::kAsSent);
    if (pose.ok()) {
      trajectory.push_back(StampedPose{static_cast<double>(update.timestamp_ns()) * 1e-9, *pose});
    }
    if (stats != nullptr && stats_status.ok()) {
      if (absl::StatusOr<TrackResult> r = wire::TrackResultFromProto(update); r.ok()) {
        stats_status = stats->WriteRow(static_cast<int64_t>(update.frame_index()), *r,
                                       update.server_timings().decode_ms(), r->timings.total_ms);
      }
    }
  }
};

void PrintWatchSummary(const WatchCommandOptions& options, const WatchedPoses& watched) {
  if (!options.json) {
    std::cerr << absl::StrFormat("%-18s %d poses\n", "watched", watched.num_poses);
    return;
  }
  JsonObject summary;
  summary.AddInt("frames", watched.num_poses);
  summary.AddInt("replayed_frames", watched.num_replayed);
  if (watched.first_index.has_value()) {
    summary.AddInt("first_frame", static_cast<int64_t>(*watched.first_index));
    summary.AddInt("last_frame", static_cast<int64_t>(*watched.last_index));
  } else {
    summary.AddNull("first_frame");
    summary.AddNull("last_frame");
  }
  summary.AddString("session_id", options.session_id);
  PrintJsonLine(summary);
}

JsonObject SessionJson(const vo::v1::SessionInfo& s) {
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
  return line;
}

}  // namespace

absl::StatusOr<WatchCommandOptions> WatchCommandOptionsFromFlags() {
  WatchCommandOptions options;
  options.session_id = absl::GetFlag(FLAGS_session);
  if (absl::Status s = RequireFlag("session", options.session_id); !s.ok()) return s;
  absl::StatusOr<TrajectoryFormat> format = FormatFromFlags();
  if (!format.ok()) return format.status();
  options.format = *format;
  const int64_t from = absl::GetFlag(FLAGS_from_frame);
  if (from < -1) return UsageError("--from_frame must be >= 0 (or -1: live only)");
  if (from >= 0) options.from_frame = static_cast<uint64_t>(from);
  options.max_poses = absl::GetFlag(FLAGS_max_poses);
  if (options.max_poses < 0) return UsageError("--max_poses must be >= 0");
  options.json = absl::GetFlag(FLAGS_json);
  absl::StatusOr<ChannelOptions> channel = ChannelOptionsFromFlags();
  if (!channel.ok()) return channel.status();
  options.channel = *std::move(channel);
  options.output_path = absl::GetFlag(FLAGS_output);
  options.stats_csv_path = absl::GetFlag(FLAGS_stats);
  return options;
}

absl::Status CliWatch() { return ParseThenRun(WatchCommandOptionsFromFlags, RunWatchCommand); }

absl::Status RunWatchCommand(const WatchCommandOptions& options) {
  absl::StatusOr<std::unique_ptr<StatsCsvFile>> stats =
      StatsCsvFile::OpenIfWanted(options.stats_csv_path);
  if (!stats.ok()) return stats.status();
  WatchedPoses watched;
  watched.stats = stats->get();
  std::unique_ptr<VoServiceClient> client = VoServiceClient::Connect(options.channel);
  absl::Status status =
      client->Watch(options.session_id, options.from_frame, [&](const vo::v1::PoseUpdate& update) {
        PrintPoseUpdate(update, options.json);
        watched.Add(update);
        return options.max_poses == 0 || watched.num_poses < options.max_poses;
      });
  if (watched.stats != nullptr && watched.stats_status.ok()) {
    watched.stats_status = watched.stats->Close();
  }
  // A watch that fails after poses arrived (the server went away) still
  // writes them: they are the session's history up to there.
  std::string kept;
  if (!options.output_path.empty() && (status.ok() || !watched.trajectory.empty())) {
    absl::Status written = CreateParentFolder(options.output_path);
    if (written.ok()) {
      written = WriteTrajectory(options.output_path, watched.trajectory, options.format);
    }
    if (!written.ok()) return written;
    std::cerr << absl::StrFormat("%-18s %s\n", "wrote", options.output_path);
    kept = absl::StrCat("; the ", watched.trajectory.size(), " poses received are in ",
                        options.output_path);
  }
  if (!status.ok()) return absl::Status(status.code(), absl::StrCat(status.message(), kept));
  if (!watched.stats_status.ok()) return watched.stats_status;
  PrintWatchSummary(options, watched);
  return absl::OkStatus();
}

absl::StatusOr<SessionsCommandOptions> SessionsCommandOptionsFromFlags() {
  absl::StatusOr<UnaryCallOptions> call = UnaryCallOptionsFromFlags();
  if (!call.ok()) return call.status();
  return SessionsCommandOptions{*std::move(call), absl::GetFlag(FLAGS_json)};
}

absl::Status CliSessions() {
  return ParseThenRun(SessionsCommandOptionsFromFlags, RunSessionsCommand);
}

absl::Status RunSessionsCommand(const SessionsCommandOptions& options) {
  std::unique_ptr<VoServiceClient> client = VoServiceClient::Connect(options.call.channel);
  absl::StatusOr<std::vector<vo::v1::SessionInfo>> sessions =
      client->ListSessions(options.call.rpc_timeout);
  if (!sessions.ok()) return sessions.status();
  if (!options.json) {
    std::cout << absl::StrFormat("%-32s  %9s  %8s  %8s  %10s  %-12s  %7s  %8s  %s\n", "session",
                                 "processed", "replayed", "rejected", "last_frame", "state",
                                 "streams", "watchers", "label");
  }
  for (const vo::v1::SessionInfo& s : *sessions) {
    if (options.json) {
      std::cout << SessionJson(s).ToString() << "\n";
      continue;
    }
    const std::string last =
        s.has_last_frame_index() ? absl::StrCat(s.last_frame_index()) : std::string("-");
    std::cout << absl::StrFormat("%-32s  %9d  %8d  %8d  %10s  %-12s  %7d  %8d  %s\n",
                                 s.session_id(), s.frames_processed(), s.frames_replayed(),
                                 s.frames_rejected(), last, StateName(s.state()),
                                 s.num_track_streams(), s.num_watchers(), s.label());
  }
  if (options.json) {
    JsonObject summary;
    summary.AddInt("sessions", static_cast<int64_t>(sessions->size()));
    PrintJsonLine(summary);
  }
  return absl::OkStatus();
}

absl::Status CliHealth() { return ParseThenRun(UnaryCallOptionsFromFlags, RunHealthCommand); }

absl::Status RunHealthCommand(const HealthCommandOptions& options) {
  std::unique_ptr<VoServiceClient> client = VoServiceClient::Connect(options.channel);
  absl::StatusOr<std::string> status = client->CheckHealth("", options.rpc_timeout);
  if (!status.ok()) {
    return absl::Status(status.status().code(),
                        absl::StrCat(options.channel.target, ": ", status.status().message()));
  }
  std::cout << *status << "\n";
  return *status == "SERVING" ? absl::OkStatus() : ReportedFailure();
}

}  // namespace vo::client
