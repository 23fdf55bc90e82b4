// vo_client batch: whole sequences distributed over several vo_server
// instances, one session per sequence, with failover when a server dies.
//
// Every sequence ends exactly once: its pose file is written (atomically,
// OUTPUT_DIR/<folder name>.txt) by the attempt that finished, or it is
// reported as failed. A sequence whose server fails is started again from
// frame 0 on another server: the session state died with the server, and a
// fresh session gives exactly the poses of an unbroken run (the engine is
// deterministic), so nothing is lost or duplicated.

#include <glog/logging.h>

#include <atomic>
#include <filesystem>
#include <functional>
#include <iostream>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <system_error>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "absl/time/clock.h"
#include "commands.h"
#include "flags.h"
#include "grpc_flags.h"
#include "vo/client/batch_plan.h"
#include "vo/client/batch_scheduler.h"
#include "vo/client/progress.h"
#include "vo/client/report.h"
#include "vo/client/sequence_input.h"
#include "vo/client/stream_client.h"
#include "vo/client/vo_service_client.h"
#include "vo/core/evaluation.h"
#include "vo/core/trajectory_io.h"

ABSL_FLAG(std::string, servers, "",
          "batch: vo_server addresses, HOST:PORT[,HOST:PORT...] (default: --server)");
ABSL_FLAG(std::string, sequences, "",
          "batch: sequence folders, DIR[,DIR...] (or --root); outputs are "
          "named after the "
          "folders");
ABSL_FLAG(std::string, root, "",
          "batch: run every subfolder of this folder that holds a times.txt, "
          "by name");
ABSL_FLAG(std::string, output_dir, "",
          "batch: folder for the pose files, one OUTPUT_DIR/<sequence folder "
          "name>.txt each");
ABSL_FLAG(bool, write_stats, false,
          "batch: also write each sequence's per-frame CSV (the columns of run --stats, with the "
          "server's decode and Track() times) to OUTPUT_DIR/<sequence folder name>.csv");
ABSL_FLAG(int32_t, parallel, 0,
          "batch: sequences streamed at once over all servers; 0 = one per server");
ABSL_FLAG(int32_t, max_attempts, 3,
          "batch: attempts of one sequence (each on the least busy healthy "
          "server) before it "
          "is reported failed");
ABSL_FLAG(double, server_wait_s, 30.0,
          "batch: when no server has been healthy for this long, the sequences "
          "still waiting "
          "fail (UNAVAILABLE) instead of waiting for ever");

namespace vo::client {
namespace {

constexpr absl::string_view kCommand = "batch";

std::vector<std::string> SplitList(const std::string& text) {
  std::vector<std::string> items;
  for (absl::string_view item : absl::StrSplit(text, ',', absl::SkipWhitespace())) {
    items.emplace_back(absl::StripAsciiWhitespace(item));
  }
  return items;
}

// Codes after which the same sequence can succeed elsewhere: the server or
// the link failed, the server lost the session (it restarted), or it is full.
// The rest (bad input, rejected options, auth) would fail on any server.
bool IsServerFailure(absl::StatusCode code) {
  switch (code) {
    case absl::StatusCode::kUnavailable:
    case absl::StatusCode::kDeadlineExceeded:
    case absl::StatusCode::kCancelled:
    case absl::StatusCode::kAborted:
    case absl::StatusCode::kInternal:
    case absl::StatusCode::kUnknown:
    case absl::StatusCode::kNotFound:
    case absl::StatusCode::kResourceExhausted:
      return true;
    default:
      return false;
  }
}

AttemptResult Classify(const absl::Status& status, absl::string_view what) {
  AttemptResult result;
  result.outcome =
      IsServerFailure(status.code()) ? AttemptOutcome::kServerFailed : AttemptOutcome::kJobFailed;
  result.status = absl::Status(status.code(), absl::StrCat(what, ": ", status.message()));
  return result;
}

AttemptResult JobFailed(const absl::Status& status) {
  return AttemptResult{AttemptOutcome::kJobFailed, status};
}

// Frames answered so far over all sequences, drawn on one bar. Callbacks come
// from several gRPC threads, hence the lock (ProgressBar is single-threaded).
class BatchProgress {
 public:
  BatchProgress(int num_sequences, int total_frames)
      : answered_(num_sequences, 0), bar_(total_frames, StderrIsTerminal()) {}

  void Set(int job, int answered) {
    std::lock_guard<std::mutex> lock(mu_);
    total_ += answered - answered_[job];
    answered_[job] = answered;
    bar_.Update(total_, absl::StrFormat("%d/%zu sequences done", done_, answered_.size()));
  }
  void Done() {
    std::lock_guard<std::mutex> lock(mu_);
    ++done_;
    bar_.Update(total_, absl::StrFormat("%d/%zu sequences done", done_, answered_.size()));
  }
  void Finish() {
    std::lock_guard<std::mutex> lock(mu_);
    bar_.Finish();
  }

 private:
  std::mutex mu_;
  std::vector<int> answered_;
  int total_ = 0;
  int done_ = 0;
  ProgressBar bar_;
};

// Writes `path` through `write(temporary path)` and a rename, so that a
// reader never sees half a file and a failed attempt leaves none.
absl::Status WriteAtomically(const std::string& path,
                             const std::function<absl::Status(const std::string&)>& write) {
  namespace fs = std::filesystem;
  const fs::path final_path(path);
  const fs::path tmp =
      final_path.parent_path() / ("." + final_path.filename().string() + ".partial");
  std::error_code ec;
  if (absl::Status s = write(tmp.string()); !s.ok()) {
    fs::remove(tmp, ec);
    return s;
  }
  fs::rename(tmp, final_path, ec);
  if (ec) {
    fs::remove(tmp, ec);
    return absl::InternalError(absl::StrCat("cannot rename to '", path, "': ", ec.message()));
  }
  return absl::OkStatus();
}

absl::Status WriteStats(const std::string& path, const std::vector<PoseRecord>& poses) {
  absl::StatusOr<std::unique_ptr<StatsCsvFile>> stats = StatsCsvFile::Open(path);
  if (!stats.ok()) return stats.status();
  for (const PoseRecord& pose : poses) {
    if (absl::Status s = (*stats)->WriteRow(static_cast<int64_t>(pose.frame_index), pose.result,
                                            pose.server_decode_ms, pose.result.timings.total_ms);
        !s.ok()) {
      return s;
    }
  }
  return (*stats)->Close();
}

}  // namespace

int RunBatchCommand() {
  // --- flags -----------------------------------------------------------------
  absl::StatusOr<EngineOptionOverrides> overrides = EngineOverridesFromFlags();
  if (!overrides.ok()) return UsageError(kCommand, overrides.status().message());
  std::vector<std::string> servers = SplitList(absl::GetFlag(FLAGS_servers));
  if (servers.empty()) servers = SplitList(absl::GetFlag(FLAGS_server));
  if (servers.empty()) return UsageError(kCommand, "--servers is required");
  const std::string output_dir = absl::GetFlag(FLAGS_output_dir);
  const bool write_stats = absl::GetFlag(FLAGS_write_stats);
  if (absl::Status s = RequireFlag("output_dir", output_dir); !s.ok()) {
    return UsageError(kCommand, s.message());
  }
  if (!absl::GetFlag(FLAGS_output).empty() || !absl::GetFlag(FLAGS_sequence).empty() ||
      !absl::GetFlag(FLAGS_gt).empty() || !absl::GetFlag(FLAGS_plot).empty()) {
    return UsageError(kCommand,
                      "--sequence, --output, --gt and --plot are per-sequence flags; batch "
                      "takes "
                      "--sequences or --root, writes --output_dir/<name>.txt and scores each "
                      "sequence against its own poses.txt");
  }
  absl::StatusOr<SequenceFlags> common = SequenceFlagsFromFlags();
  if (!common.ok()) return UsageError(kCommand, common.status().message());
  const SequenceFlags& sequence_flags = *common;
  absl::StatusOr<SendFlags> send = SendFlagsFromFlags();
  if (!send.ok()) return UsageError(kCommand, send.status().message());
  const StreamOptions& stream_template = send->stream;
  BatchSchedulerOptions scheduling;
  scheduling.num_servers = static_cast<int>(servers.size());
  scheduling.parallel = absl::GetFlag(FLAGS_parallel);
  scheduling.max_attempts = absl::GetFlag(FLAGS_max_attempts);
  const double server_wait_s = absl::GetFlag(FLAGS_server_wait_s);
  if (!(server_wait_s >= 0.0)) return UsageError(kCommand, "--server_wait_s must be >= 0");
  scheduling.no_server_timeout = absl::Seconds(server_wait_s);
  if (absl::Status s = scheduling.Validate(); !s.ok()) {
    return UsageError(kCommand, absl::StrCat("--parallel / --max_attempts: ", s.message()));
  }

  // --- inputs, checked before any server is contacted ------------------------
  absl::StatusOr<std::vector<BatchSequence>> sequences =
      FindBatchSequences(SplitList(absl::GetFlag(FLAGS_sequences)), absl::GetFlag(FLAGS_root));
  if (!sequences.ok()) {
    if (sequences.status().code() == absl::StatusCode::kInvalidArgument) {
      return UsageError(kCommand, sequences.status().message());
    }
    return Failure(kCommand, sequences.status());
  }
  absl::StatusOr<StereoOdometryOptions> engine = EngineOptionsFromFlags(*overrides);
  if (!engine.ok()) return Failure(kCommand, engine.status());
  const int n = static_cast<int>(sequences->size());
  std::vector<std::optional<SequenceInput>> inputs(n);
  std::vector<std::optional<GroundTruth>> ground_truths(n);
  int total_frames = 0;
  for (int i = 0; i < n; ++i) {
    SequenceInputOptions input_options;
    input_options.dir = (*sequences)[i].dir;
    input_options.calib_path = absl::GetFlag(FLAGS_calib);
    input_options.camera = sequence_flags.camera;
    absl::StatusOr<SequenceInput> input = SequenceInput::Open(input_options);
    if (!input.ok()) return Failure(kCommand, input.status());
    absl::StatusOr<std::optional<GroundTruth>> gt =
        LoadGroundTruth("", input->ground_truth_path(), input->num_frames());
    if (!gt.ok()) return Failure(kCommand, gt.status());
    total_frames += input->num_frames();
    inputs[i] = *std::move(input);
    ground_truths[i] = *std::move(gt);
  }
  {
    std::error_code ec;
    std::filesystem::create_directories(output_dir, ec);
    if (ec) {
      return Failure(kCommand,
                     absl::PermissionDeniedError(absl::StrCat("cannot create --output_dir '",
                                                              output_dir, "': ", ec.message())));
    }
  }

  // One set of TLS and token flags for every server of the batch.
  absl::StatusOr<ChannelOptions> channel_flags = ChannelOptionsFromFlags();
  if (!channel_flags.ok()) return UsageError(kCommand, channel_flags.status().message());
  std::vector<std::unique_ptr<VoServiceClient>> clients;
  for (const std::string& server : servers) {
    ChannelOptions channel = *channel_flags;
    channel.target = server;
    clients.push_back(VoServiceClient::Connect(channel));
  }
  const absl::Duration rpc_timeout = RpcTimeoutFromFlags();
  LOG(INFO) << "batch: " << n << " sequences (" << total_frames << " frames) over "
            << servers.size() << " server(s), "
            << (scheduling.parallel > 0 ? scheduling.parallel : scheduling.num_servers)
            << " at once";

  // --- the attempts ----------------------------------------------------------
  std::vector<BatchSequenceReport> reports(n);
  for (int i = 0; i < n; ++i) {
    reports[i].name = (*sequences)[i].name;
    reports[i].dir = (*sequences)[i].dir;
    reports[i].output = BatchOutputPath(output_dir, reports[i].name);
  }
  BatchProgress progress(n, total_frames);

  const RunAttemptFn run = [&](int job, int server, int attempt) -> AttemptResult {
    const SequenceInput& input = *inputs[job];
    BatchSequenceReport& report = reports[job];  // this job's slot: one attempt at a time
    report.server = servers[server];
    report.retries = attempt - 1;
    VoServiceClient& client = *clients[server];
    progress.Set(job, 0);
    SessionSpec spec =
        SessionSpecForSequence(input, *engine, absl::StrCat("vo_client batch ", report.name));
    if (ground_truths[job].has_value()) spec.world_from_cam0 = StartPose(ground_truths[job]);
    absl::StatusOr<CreatedSession> session = client.CreateSession(spec, rpc_timeout);
    if (!session.ok()) {
      return Classify(session.status(), absl::StrCat("CreateSession on ", servers[server]));
    }
    StreamOptions stream = stream_template;
    std::atomic<int> answered{0};
    stream.on_pose = [&progress, &answered, job](const PoseRecord&) {
      progress.Set(job, ++answered);
    };
    std::unique_ptr<FrameSource> source =
        MakeSequenceFrameSource(&input, send->encoding, send->jpeg_quality);
    absl::StatusOr<StreamResult> result = StreamFrames(client, session->id, *source, stream);
    if (absl::StatusOr<vo::v1::SessionInfo> closed = client.CloseSession(session->id, rpc_timeout);
        !closed.ok() && result.ok()) {
      LOG(WARNING) << "batch: CloseSession on " << servers[server] << ": " << closed.status();
    }
    if (!result.ok()) {
      AttemptResult failed = Classify(result.status(), absl::StrCat("stream to ", servers[server]));
      LOG(WARNING) << "batch: " << report.name << " attempt " << attempt << " on "
                   << servers[server] << " failed: " << failed.status
                   << (failed.outcome == AttemptOutcome::kServerFailed ? " (will move)" : "");
      progress.Set(job, 0);
      return failed;
    }

    Trajectory trajectory;
    int lost = 0;
    for (const PoseRecord& pose : result->poses) {
      if (!pose.error.ok()) {
        // Like stream and run: a frame the server could not use fails the
        // sequence, on any server.
        return JobFailed(absl::Status(
            pose.error.code(),
            absl::StrCat(result->num_frame_errors, " frame(s) rejected; first: frame ",
                         pose.frame_index, " ('", input.LeftImagePath(pose.source_index),
                         "'): ", pose.error.message())));
      }
      if (pose.result.state == TrackingState::kLost) ++lost;
      trajectory.push_back(StampedPose{static_cast<double>(pose.result.timestamp_ns) * 1e-9,
                                       pose.result.world_from_cam});
    }
    std::optional<EvaluationResult> score;
    if (ground_truths[job].has_value()) {
      absl::StatusOr<EvaluationResult> evaluated = EvaluateTrajectory(
          ground_truths[job]->world_from_cam, PosesOf(trajectory), sequence_flags.evaluation);
      if (!evaluated.ok()) return JobFailed(evaluated.status());
      score = *std::move(evaluated);
    }
    if (absl::Status s = WriteAtomically(report.output,
                                         [&](const std::string& tmp) {
                                           return WriteTrajectory(tmp, trajectory,
                                                                  sequence_flags.format);
                                         });
        !s.ok()) {
      return JobFailed(s);
    }
    if (write_stats) {
      const std::string csv = std::filesystem::path(report.output).replace_extension(".csv");
      if (absl::Status s = WriteAtomically(
              csv, [&](const std::string& tmp) { return WriteStats(tmp, result->poses); });
          !s.ok()) {
        return JobFailed(s);
      }
    }
    report.frames = static_cast<int>(trajectory.size());
    report.lost_frames = lost;
    report.fps = result->fps;
    report.wall_time_s = result->wall_time_s;
    report.evaluation = std::move(score);
    progress.Done();
    LOG(INFO) << "batch: " << report.name << " done on " << servers[server] << " (" << report.frames
              << " frames, " << absl::StrFormat("%.1f", report.fps) << " fps"
              << (attempt > 1 ? absl::StrCat(", attempt ", attempt) : std::string()) << ")";
    return AttemptResult{AttemptOutcome::kDone, absl::OkStatus()};
  };

  const ProbeServerFn probe = [&](int server) {
    absl::StatusOr<std::string> health = clients[server]->CheckHealth("", absl::Seconds(3));
    const bool ok = health.ok() && *health == "SERVING";
    if (!ok) {
      LOG(WARNING) << "batch: " << servers[server] << " is not usable ("
                   << (health.ok() ? *health : health.status().ToString())
                   << "); probing again in 2 s";
    }
    return ok;
  };

  const absl::Time start = absl::Now();
  std::vector<JobRecord> records = RunBatch(n, scheduling, run, probe);
  const double wall_time_s = absl::ToDoubleSeconds(absl::Now() - start);
  progress.Finish();
  for (int i = 0; i < n; ++i) {
    reports[i].status = records[i].status;
    if (records[i].attempts > 0) reports[i].retries = records[i].attempts - 1;
    if (!records[i].status.ok()) {
      reports[i].frames = 0;
      reports[i].fps = 0.0;
      reports[i].evaluation.reset();
    }
  }

  // --- summary ---------------------------------------------------------------
  const BatchTotals totals = SumBatch(reports, wall_time_s);
  const bool json = absl::GetFlag(FLAGS_json);
  std::ostream& summary = json ? std::cerr : std::cout;
  summary << FormatBatchTable(reports, totals);
  summary.flush();
  if (json) {
    std::fflush(stderr);
    std::cout << BatchJson(reports, totals) << std::endl;
  }
  return totals.failed == 0 ? kExitOk : kExitFailure;
}

}  // namespace vo::client
