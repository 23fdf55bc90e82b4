#include "vo/client/stream_batch.h"

#include <glog/logging.h>

#include <atomic>
#include <filesystem>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <system_error>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/time/clock.h"
#include "vo/client/report.h"

namespace vo::client {
namespace {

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

// Frames answered so far over all sequences. Answers come from several gRPC
// threads, hence the lock, which also keeps on_progress to one call at a time.
class BatchProgress {
 public:
  BatchProgress(int num_sequences, int total_frames, std::function<void(int, int, int)> on_progress)
      : answered_(num_sequences, 0),
        total_frames_(total_frames),
        on_progress_(std::move(on_progress)) {}

  void Set(int job, int answered) {
    std::lock_guard<std::mutex> lock(mu_);
    total_ += answered - answered_[job];
    answered_[job] = answered;
    Report();
  }
  void Done() {
    std::lock_guard<std::mutex> lock(mu_);
    ++done_;
    Report();
  }

 private:
  void Report() {
    if (on_progress_) on_progress_(total_, total_frames_, done_);
  }

  std::mutex mu_;
  std::vector<int> answered_;
  const int total_frames_;
  int total_ = 0;
  int done_ = 0;
  const std::function<void(int, int, int)> on_progress_;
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

// One opened sequence of the batch.
struct BatchJob {
  std::optional<SequenceInput> input;
  std::optional<GroundTruth> ground_truth;
};

// The sequences and their ground truth, all read before any server is
// contacted so that a bad input costs no server time.
absl::StatusOr<std::vector<BatchJob>> OpenJobs(const StreamBatchOptions& options,
                                               int* total_frames) {
  std::vector<BatchJob> jobs(options.sequences.size());
  *total_frames = 0;
  for (size_t i = 0; i < jobs.size(); ++i) {
    SequenceInputOptions input_options;
    input_options.dir = options.sequences[i].dir;
    input_options.calib_path = options.calib_path;
    input_options.camera = options.camera;
    absl::StatusOr<SequenceInput> input = SequenceInput::Open(input_options);
    if (!input.ok()) return input.status();
    const std::string gt_path = options.ground_truth_dir.empty()
                                    ? std::string()
                                    : (std::filesystem::path(options.ground_truth_dir) /
                                       (options.sequences[i].name + ".txt"))
                                          .string();
    absl::StatusOr<std::optional<GroundTruth>> gt =
        LoadGroundTruth(gt_path, input->ground_truth_path(), input->num_frames());
    if (!gt.ok()) return gt.status();
    *total_frames += input->num_frames();
    jobs[i].input = *std::move(input);
    jobs[i].ground_truth = *std::move(gt);
  }
  return jobs;
}

// The attempts of one batch: what RunBatch calls from its workers.
class BatchRun {
 public:
  BatchRun(const StreamBatchOptions& options, std::vector<BatchJob> jobs, int total_frames)
      : options_(options),
        jobs_(std::move(jobs)),
        reports_(jobs_.size()),
        progress_(static_cast<int>(jobs_.size()), total_frames, options.on_progress) {
    for (const std::string& server : options.servers) {
      ChannelOptions channel = options.channel;
      channel.target = server;
      clients_.push_back(VoServiceClient::Connect(channel));
    }
    for (size_t i = 0; i < jobs_.size(); ++i) {
      reports_[i].name = options.sequences[i].name;
      reports_[i].dir = options.sequences[i].dir;
      reports_[i].output = BatchOutputPath(options.output_dir, reports_[i].name);
    }
  }

  AttemptResult Attempt(int job, int server, int attempt);
  bool Probe(int server);
  std::vector<BatchSequenceReport>& reports() { return reports_; }

 private:
  // Scores and writes a finished stream; JobFailed for a rejected frame.
  AttemptResult Finish(int job, const StreamResult& result);

  const StreamBatchOptions& options_;
  const std::vector<BatchJob> jobs_;
  std::vector<std::unique_ptr<VoServiceClient>> clients_;
  // One slot per job, written only by that job's attempt (one at a time).
  std::vector<BatchSequenceReport> reports_;
  BatchProgress progress_;
};

AttemptResult BatchRun::Attempt(int job, int server, int attempt) {
  const SequenceInput& input = *jobs_[job].input;
  const std::string& address = options_.servers[server];
  BatchSequenceReport& report = reports_[job];
  report.server = address;
  report.retries = attempt - 1;
  VoServiceClient& client = *clients_[server];
  progress_.Set(job, 0);
  SessionSpec spec =
      SessionSpecForSequence(input, options_.engine, absl::StrCat("vo_client batch ", report.name));
  if (jobs_[job].ground_truth.has_value())
    spec.world_from_cam0 = StartPose(jobs_[job].ground_truth);
  absl::StatusOr<CreatedSession> session = client.CreateSession(spec, options_.rpc_timeout);
  if (!session.ok()) return Classify(session.status(), absl::StrCat("CreateSession on ", address));
  StreamOptions stream = options_.stream;
  std::atomic<int> answered{0};
  stream.on_pose = [this, &answered, job](const PoseRecord&) { progress_.Set(job, ++answered); };
  std::unique_ptr<FrameSource> source =
      MakeSequenceFrameSource(&input, options_.encoding, options_.jpeg_quality);
  absl::StatusOr<StreamResult> result = StreamFrames(client, session->id, *source, stream);
  if (absl::StatusOr<vo::v1::SessionInfo> closed =
          client.CloseSession(session->id, options_.rpc_timeout);
      !closed.ok() && result.ok()) {
    LOG(WARNING) << "batch: CloseSession on " << address << ": " << closed.status();
  }
  if (!result.ok()) {
    AttemptResult failed = Classify(result.status(), absl::StrCat("stream to ", address));
    LOG(WARNING) << "batch: " << report.name << " attempt " << attempt << " on " << address
                 << " failed: " << failed.status
                 << (failed.outcome == AttemptOutcome::kServerFailed ? " (will move)" : "");
    progress_.Set(job, 0);
    return failed;
  }
  AttemptResult finished = Finish(job, *result);
  if (finished.outcome == AttemptOutcome::kDone) {
    progress_.Done();
    LOG(INFO) << "batch: " << report.name << " done on " << address << " (" << report.frames
              << " frames, " << absl::StrFormat("%.1f", report.fps) << " fps"
              << (attempt > 1 ? absl::StrCat(", attempt ", attempt) : std::string()) << ")";
  }
  return finished;
}

AttemptResult BatchRun::Finish(int job, const StreamResult& result) {
  const SequenceInput& input = *jobs_[job].input;
  BatchSequenceReport& report = reports_[job];
  Trajectory trajectory;
  int lost = 0;
  for (const PoseRecord& pose : result.poses) {
    if (!pose.error.ok()) {
      // Like stream and run: a frame the server could not use fails the
      // sequence, on any server.
      return JobFailed(
          absl::Status(pose.error.code(),
                       absl::StrCat(result.num_frame_errors, " frame(s) rejected; first: frame ",
                                    pose.frame_index, " ('", input.LeftImagePath(pose.source_index),
                                    "'): ", pose.error.message())));
    }
    if (pose.result.state == TrackingState::kLost) ++lost;
    trajectory.push_back(StampedPose{static_cast<double>(pose.result.timestamp_ns) * 1e-9,
                                     pose.result.world_from_cam});
  }
  std::optional<EvaluationResult> score;
  if (jobs_[job].ground_truth.has_value()) {
    absl::StatusOr<EvaluationResult> evaluated = EvaluateTrajectory(
        jobs_[job].ground_truth->world_from_cam, PosesOf(trajectory), options_.evaluation);
    if (!evaluated.ok()) return JobFailed(evaluated.status());
    score = *std::move(evaluated);
  }
  if (absl::Status s = WriteAtomically(report.output,
                                       [&](const std::string& tmp) {
                                         return WriteTrajectory(tmp, trajectory, options_.format);
                                       });
      !s.ok()) {
    return JobFailed(s);
  }
  if (options_.write_stats) {
    const std::string csv = std::filesystem::path(report.output).replace_extension(".csv");
    if (absl::Status s = WriteAtomically(
            csv, [&](const std::string& tmp) { return WriteStats(tmp, result.poses); });
        !s.ok()) {
      return JobFailed(s);
    }
  }
  report.frames = static_cast<int>(trajectory.size());
  report.lost_frames = lost;
  report.fps = result.fps;
  report.wall_time_s = result.wall_time_s;
  report.evaluation = std::move(score);
  return AttemptResult{AttemptOutcome::kDone, absl::OkStatus()};
}

bool BatchRun::Probe(int server) {
  absl::StatusOr<std::string> health = clients_[server]->CheckHealth("", absl::Seconds(3));
  const bool ok = health.ok() && *health == "SERVING";
  if (!ok) {
    LOG(WARNING) << "batch: " << options_.servers[server] << " is not usable ("
                 << (health.ok() ? *health : health.status().ToString())
                 << "); probing again in 2 s";
  }
  return ok;
}

}  // namespace

absl::StatusOr<StreamBatchReport> StreamBatch(const StreamBatchOptions& options) {
  if (options.servers.empty()) return absl::InvalidArgumentError("no servers");
  BatchSchedulerOptions scheduling = options.scheduling;
  scheduling.num_servers = static_cast<int>(options.servers.size());
  if (absl::Status s = scheduling.Validate(); !s.ok()) return s;
  int total_frames = 0;
  absl::StatusOr<std::vector<BatchJob>> jobs = OpenJobs(options, &total_frames);
  if (!jobs.ok()) return jobs.status();
  std::error_code ec;
  std::filesystem::create_directories(options.output_dir, ec);
  if (ec) {
    return absl::PermissionDeniedError(
        absl::StrCat("cannot create --output_dir '", options.output_dir, "': ", ec.message()));
  }
  const int n = static_cast<int>(options.sequences.size());
  LOG(INFO) << "batch: " << n << " sequences (" << total_frames << " frames) over "
            << options.servers.size() << " server(s), "
            << (scheduling.parallel > 0 ? scheduling.parallel : scheduling.num_servers)
            << " at once";

  BatchRun run(options, *std::move(jobs), total_frames);
  const absl::Time start = absl::Now();
  const std::vector<JobRecord> records = RunBatch(
      n, scheduling,
      [&run](int job, int server, int attempt) { return run.Attempt(job, server, attempt); },
      [&run](int server) { return run.Probe(server); });
  const double wall_time_s = absl::ToDoubleSeconds(absl::Now() - start);
  StreamBatchReport report;
  report.sequences = std::move(run.reports());
  for (int i = 0; i < n; ++i) {
    BatchSequenceReport& sequence = report.sequences[i];
    sequence.status = records[i].status;
    if (records[i].attempts > 0) sequence.retries = records[i].attempts - 1;
    if (!records[i].status.ok()) {
      sequence.frames = 0;
      sequence.fps = 0.0;
      sequence.evaluation.reset();
    }
  }
  report.totals = SumBatch(report.sequences, wall_time_s);
  return report;
}

}  // namespace vo::client
