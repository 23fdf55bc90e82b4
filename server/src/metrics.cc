#include "metrics.h"

#include <httplib.h>

#include <chrono>
#include <thread>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace vo::server {
namespace {

constexpr const char* kStageNames[kNumStages] = {"queue",  "decode",      "pyramid", "detect",
                                                 "stereo", "temporal",    "motion",  "dense",
                                                 "track",  "server_total"};
constexpr const char* kStateNames[3] = {"initializing", "tracking", "lost"};

int StateIndex(TrackingState state) {
  switch (state) {
    case TrackingState::kInitializing:
      return 0;
    case TrackingState::kTracking:
      return 1;
    case TrackingState::kLost:
      return 2;
  }
  return 2;
}

int CodeIndex(absl::StatusCode code) {
  const int c = static_cast<int>(code);
  return (c >= 0 && c < 17) ? c : static_cast<int>(absl::StatusCode::kUnknown);
}

// Prometheus floats: Go-style shortest text is not required; %.9g is exact
// enough for bucket bounds and sums of milliseconds.
std::string Num(double v) { return absl::StrFormat("%.9g", v); }

}  // namespace

Metrics::Metrics()
    // 0.5 ms .. 5 s: the decode of a KITTI PNG pair is a few ms, a frame of
    // the engine tens of ms; the tail catches overloaded servers.
    : bucket_bounds_s_{0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05,
                       0.1,    0.25,  0.5,    1.0,   2.5,  5.0} {
  for (Histogram& h : histograms_) h.bucket_counts.assign(bucket_bounds_s_.size(), 0);
}

void Metrics::SessionCreated() { sessions_created_.fetch_add(1, std::memory_order_relaxed); }
void Metrics::SessionAdopted() { sessions_adopted_.fetch_add(1, std::memory_order_relaxed); }
uint64_t Metrics::sessions_adopted() const { return sessions_adopted_.load(); }

void Metrics::SessionEnded(SessionEndReason reason) {
  sessions_ended_[reason == SessionEndReason::kClosed ? 0 : 1].fetch_add(1,
                                                                         std::memory_order_relaxed);
}

void Metrics::SessionCreateFailed(absl::StatusCode code) {
  session_create_errors_[CodeIndex(code)].fetch_add(1, std::memory_order_relaxed);
}

void Metrics::FrameProcessed(TrackingState state) {
  frames_processed_[StateIndex(state)].fetch_add(1, std::memory_order_relaxed);
}

void Metrics::FrameReplayed() { frames_replayed_.fetch_add(1, std::memory_order_relaxed); }

void Metrics::FrameRejected(absl::StatusCode code) {
  frame_errors_[CodeIndex(code)].fetch_add(1, std::memory_order_relaxed);
}

void Metrics::StreamStarted(StreamKind kind) {
  streams_active_[kind == StreamKind::kTrack ? 0 : 1].fetch_add(1, std::memory_order_relaxed);
}

void Metrics::StreamEnded(StreamKind kind) {
  streams_active_[kind == StreamKind::kTrack ? 0 : 1].fetch_sub(1, std::memory_order_relaxed);
}

void Metrics::ObserveStageMs(Stage stage, double ms) {
  const double s = ms * 1e-3;
  std::lock_guard<std::mutex> lock(histogram_mu_);
  Histogram& h = histograms_[static_cast<int>(stage)];
  for (size_t i = 0; i < bucket_bounds_s_.size(); ++i) {
    if (s <= bucket_bounds_s_[i]) {
      ++h.bucket_counts[i];
      break;
    }
  }
  ++h.count;
  h.sum_s += s;
}

int64_t Metrics::active_sessions() const {
  return static_cast<int64_t>(sessions_created_.load() + sessions_adopted_.load()) -
         static_cast<int64_t>(sessions_ended_[0].load() + sessions_ended_[1].load());
}

uint64_t Metrics::frames_processed() const {
  return frames_processed_[0].load() + frames_processed_[1].load() + frames_processed_[2].load();
}

uint64_t Metrics::frames_replayed() const { return frames_replayed_.load(); }

uint64_t Metrics::frame_errors(absl::StatusCode code) const {
  return frame_errors_[CodeIndex(code)].load();
}

std::string Metrics::RenderPrometheus() const {
  std::string out;
  auto header = [&out](const char* name, const char* type, const char* help) {
    absl::StrAppend(&out, "# HELP ", name, " ", help, "\n# TYPE ", name, " ", type, "\n");
  };
  header("vo_sessions_active", "gauge", "Sessions currently held by the server.");
  absl::StrAppend(&out, "vo_sessions_active ", active_sessions(), "\n");
  header("vo_sessions_created_total", "counter", "Sessions created.");
  absl::StrAppend(&out, "vo_sessions_created_total ", sessions_created_.load(), "\n");
  header("vo_sessions_adopted_total", "counter",
         "Sessions taken over from another replica's checkpoints (its lease had run out).");
  absl::StrAppend(&out, "vo_sessions_adopted_total ", sessions_adopted_.load(), "\n");
  header("vo_sessions_ended_total", "counter", "Sessions closed by a client or evicted when idle.");
  absl::StrAppend(&out, "vo_sessions_ended_total{reason=\"closed\"} ", sessions_ended_[0].load(),
                  "\n", "vo_sessions_ended_total{reason=\"evicted\"} ", sessions_ended_[1].load(),
                  "\n");
  header("vo_session_create_errors_total", "counter", "CreateSession calls refused, by code.");
  for (int c = 1; c < kNumCodes; ++c) {
    const uint64_t v = session_create_errors_[c].load();
    if (v == 0) continue;
    absl::StrAppend(&out, "vo_session_create_errors_total{code=\"",
                    absl::StatusCodeToString(static_cast<absl::StatusCode>(c)), "\"} ", v, "\n");
  }
  header("vo_frames_processed_total", "counter",
         "Frames run through the engine, by tracking state.");
  for (int i = 0; i < 3; ++i) {
    absl::StrAppend(&out, "vo_frames_processed_total{state=\"", kStateNames[i], "\"} ",
                    frames_processed_[i].load(), "\n");
  }
  header("vo_frames_replayed_total", "counter",
         "Frames answered from a stored trajectory (resends after a resume).");
  absl::StrAppend(&out, "vo_frames_replayed_total ", frames_replayed_.load(), "\n");
  header("vo_frame_errors_total", "counter", "Frames answered with a per-frame error, by code.");
  for (int c = 1; c < kNumCodes; ++c) {
    const uint64_t v = frame_errors_[c].load();
    if (v == 0) continue;
    absl::StrAppend(&out, "vo_frame_errors_total{code=\"",
                    absl::StatusCodeToString(static_cast<absl::StatusCode>(c)), "\"} ", v, "\n");
  }
  header("vo_streams_active", "gauge", "Open streaming RPCs, by method.");
  absl::StrAppend(&out, "vo_streams_active{method=\"Track\"} ", streams_active_[0].load(), "\n",
                  "vo_streams_active{method=\"WatchSession\"} ", streams_active_[1].load(), "\n");

  header("vo_stage_duration_seconds", "histogram", "Per-frame time by stage.");
  std::lock_guard<std::mutex> lock(histogram_mu_);
  for (int s = 0; s < kNumStages; ++s) {
    const Histogram& h = histograms_[s];
    uint64_t cumulative = 0;
    for (size_t i = 0; i < bucket_bounds_s_.size(); ++i) {
      cumulative += h.bucket_counts[i];
      absl::StrAppend(&out, "vo_stage_duration_seconds_bucket{stage=\"", kStageNames[s], "\",le=\"",
                      Num(bucket_bounds_s_[i]), "\"} ", cumulative, "\n");
    }
    absl::StrAppend(&out, "vo_stage_duration_seconds_bucket{stage=\"", kStageNames[s],
                    "\",le=\"+Inf\"} ", h.count, "\n");
    absl::StrAppend(&out, "vo_stage_duration_seconds_sum{stage=\"", kStageNames[s], "\"} ",
                    Num(h.sum_s), "\n");
    absl::StrAppend(&out, "vo_stage_duration_seconds_count{stage=\"", kStageNames[s], "\"} ",
                    h.count, "\n");
  }
  return out;
}

absl::Status SplitHostPort(const std::string& address, std::string* host, int* port) {
  const size_t colon = address.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == address.size()) {
    return absl::InvalidArgumentError(absl::StrCat("address '", address, "' is not HOST:PORT"));
  }
  std::string h = address.substr(0, colon);
  if (h.size() >= 2 && h.front() == '[' && h.back() == ']') h = h.substr(1, h.size() - 2);
  int p = 0;
  if (!absl::SimpleAtoi(address.substr(colon + 1), &p) || p < 0 || p > 65535) {
    return absl::InvalidArgumentError(
        absl::StrCat("address '", address, "' has a bad port (expected 0..65535)"));
  }
  *host = h;
  *port = p;
  return absl::OkStatus();
}

struct MetricsHttpServer::Impl {
  httplib::Server http;
  std::thread thread;
};

MetricsHttpServer::MetricsHttpServer(std::unique_ptr<Impl> impl, int port)
    : impl_(std::move(impl)), port_(port) {}

absl::StatusOr<std::unique_ptr<MetricsHttpServer>> MetricsHttpServer::Start(
    const std::string& listen, const Metrics* metrics) {
  std::string host;
  int port = 0;
  if (absl::Status s = SplitHostPort(listen, &host, &port); !s.ok()) return s;
  auto impl = std::make_unique<Impl>();
  impl->http.Get("/metrics", [metrics](const httplib::Request&, httplib::Response& res) {
    res.set_content(metrics->RenderPrometheus(), "text/plain; version=0.0.4; charset=utf-8");
  });
  // The pool serves scrapes; a handful of threads is plenty.
  impl->http.new_task_queue = [] { return new httplib::ThreadPool(2); };
  int bound = port;
  if (port == 0) {
    bound = impl->http.bind_to_any_port(host.c_str());
    if (bound < 0) bound = 0;
  } else if (!impl->http.bind_to_port(host.c_str(), port)) {
    bound = 0;
  }
  if (bound <= 0) {
    return absl::UnavailableError(absl::StrCat("cannot listen for metrics on ", listen));
  }
  Impl* raw = impl.get();
  impl->thread = std::thread([raw] { raw->http.listen_after_bind(); });
  // httplib's stop() is a no-op until the listen loop has started, so a stop
  // right after Start would leave the thread running forever: wait (bounded)
  // for the loop to come up.
  for (int i = 0; i < 5000 && !raw->http.is_running(); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  return std::unique_ptr<MetricsHttpServer>(new MetricsHttpServer(std::move(impl), bound));
}

MetricsHttpServer::~MetricsHttpServer() {
  impl_->http.stop();
  if (impl_->thread.joinable()) impl_->thread.join();
}

}  // namespace vo::server
