#include "vo/client/stream_client.h"

#include <glog/logging.h>
#include <grpcpp/grpcpp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <deque>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "vo/core/kitti_sequence.h"
#include "vo/wire/track_result_conversion.h"

namespace vo::client {
namespace {

namespace v1 = ::vo::v1;
using SteadyClock = std::chrono::steady_clock;

double MsBetween(SteadyClock::time_point a, SteadyClock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

// ---------------------------------------------------------------------------
// Frames of a SequenceInput.

class SequenceFrameSource final : public FrameSource {
 public:
  SequenceFrameSource(const SequenceInput* input, FrameEncoding encoding, int jpeg_quality)
      : input_(input), encoding_(encoding), jpeg_quality_(jpeg_quality) {}

  int num_frames() const override { return input_->num_frames(); }

  absl::StatusOr<v1::Frame> Load(int index) const override {
    if (index < 0 || index >= num_frames()) {
      return absl::OutOfRangeError(
          absl::StrCat("frame ", index, " is out of range [0, ", num_frames(), ")"));
    }
    v1::Frame frame;
    frame.set_timestamp_ns(input_->timestamps_ns()[index]);
    const std::string left_path = input_->LeftImagePath(index);
    const std::string right_path = input_->RightImagePath(index);
    if (encoding_ == FrameEncoding::kPng) {
      // As stored: no decode here, and the server decodes exactly the bytes
      // an in-process run would read.
      absl::StatusOr<std::string> left = ReadFileToString(left_path);
      if (!left.ok()) return left.status();
      absl::StatusOr<std::string> right = ReadFileToString(right_path);
      if (!right.ok()) return right.status();
      *frame.mutable_left() = EncodedImage(*std::move(left), FrameEncoding::kPng);
      *frame.mutable_right() = EncodedImage(*std::move(right), FrameEncoding::kPng);
      return frame;
    }
    cv::Mat left, right;
    if (input_->raw_calibration().has_value()) {
      // Raw input: send the raw pixels, the server rectifies.
      absl::StatusOr<cv::Mat> l = DecodeFile(left_path);
      if (!l.ok()) return l.status();
      absl::StatusOr<cv::Mat> r = DecodeFile(right_path);
      if (!r.ok()) return r.status();
      left = *std::move(l);
      right = *std::move(r);
    } else {
      absl::StatusOr<StereoFrame> decoded = input_->LoadFrame(index);
      if (!decoded.ok()) return decoded.status();
      left = std::move(decoded->left);
      right = std::move(decoded->right);
    }
    absl::StatusOr<v1::Image> l = EncodeImage(left, encoding_, jpeg_quality_);
    if (!l.ok()) return l.status();
    absl::StatusOr<v1::Image> r = EncodeImage(right, encoding_, jpeg_quality_);
    if (!r.ok()) return r.status();
    *frame.mutable_left() = *std::move(l);
    *frame.mutable_right() = *std::move(r);
    return frame;
  }

 private:
  static absl::StatusOr<cv::Mat> DecodeFile(const std::string& path) {
    absl::StatusOr<std::string> bytes = ReadFileToString(path);
    if (!bytes.ok()) return bytes.status();
    return DecodeGrayImage(*bytes, path);
  }

  const SequenceInput* const input_;
  const FrameEncoding encoding_;
  const int jpeg_quality_;
};

class PreloadedFrameSource final : public FrameSource {
 public:
  explicit PreloadedFrameSource(std::vector<absl::StatusOr<v1::Frame>> frames)
      : frames_(std::move(frames)) {}

  int num_frames() const override { return static_cast<int>(frames_.size()); }

  absl::StatusOr<v1::Frame> Load(int index) const override {
    if (index < 0 || index >= num_frames()) {
      return absl::OutOfRangeError(
          absl::StrCat("frame ", index, " is out of range [0, ", num_frames(), ")"));
    }
    return frames_[index];
  }

 private:
  const std::vector<absl::StatusOr<v1::Frame>> frames_;
};

bool IsRetryable(grpc::StatusCode code) {
  switch (code) {
    case grpc::StatusCode::UNAVAILABLE:  // link down, server restarting or draining
    case grpc::StatusCode::CANCELLED:    // the server (or a proxy) dropped the stream
    case grpc::StatusCode::ABORTED:
    case grpc::StatusCode::INTERNAL:  // e.g. RST_STREAM mid-message
    case grpc::StatusCode::UNKNOWN:
    case grpc::StatusCode::DEADLINE_EXCEEDED:  // this attempt stalled
      return true;
    default:
      return false;
  }
}

// A frame on its way: kept until answered so it can be resent after a
// reconnect.
struct Outgoing {
  int source_index = 0;
  std::shared_ptr<const v1::Frame> frame;
  int64_t bytes = 0;
  SteadyClock::time_point sent;
};

class TrackCall;

// State shared by the producer thread, the caller's thread and the gRPC
// reactions of the current TrackCall, all under mu_.
struct StreamState {
  StreamState(const FrameSource& source, const StreamOptions& options, std::string session_id)
      : source(source), options(options), session_id(std::move(session_id)) {}

  const FrameSource& source;
  const StreamOptions& options;
  const std::string session_id;

  std::mutex mu;
  std::condition_variable cv;
  std::deque<Outgoing> unsent;   // loaded (or to be resent), not sent on this call
  std::deque<Outgoing> unacked;  // sent on the current call, not answered
  bool producer_done = false;
  absl::Status producer_status;
  bool stop = false;
  TrackCall* call = nullptr;  // the current attempt
  absl::Status fatal;         // protocol violation: do not retry
  std::vector<std::optional<PoseRecord>> answers;
  int num_answered = 0;
  int64_t bytes_sent = 0;
  std::optional<SteadyClock::time_point> first_send;
  SteadyClock::time_point last_answer;

  int capacity() const { return std::max(1, options.window) + 4; }
};

// One Track stream attempt.
//
// Writes are started from reactions and from the producer thread (a frame
// became available while the window had room), so the call holds a hold
// (AddHold before StartCall) until it has half-closed or failed. Any thread
// that starts an operation from outside a reaction pins the call first
// (ext_pins), and the hold is only released when no pin is held, so OnDone
// (after which the reactor is destroyed) cannot run under it. Reads run in
// their own chain of reactions: one read in flight, one write in flight.
class TrackCall final : public grpc::ClientBidiReactor<v1::Frame, v1::PoseUpdate> {
 public:
  TrackCall(StreamState* state, absl::Time deadline) : s_(state) {
    context_.set_deadline(absl::ToChronoTime(deadline));
  }

  void Start(v1::VisualOdometry::Stub* stub) {
    AddSessionMetadata(s_->session_id, &context_);
    stub->async()->Track(&context_, this);
    AddHold();
    StartRead(&response_);
    StartCall();
    // Only now may the producer kick us: the stream is bound and held.
    // Frames it queued before are picked up by the Kick below.
    // (A call that already failed and finished must not become current.)
    {
      std::lock_guard<std::mutex> lock(s_->mu);
      if (!done_) s_->call = this;
    }
    Kick();
  }

  grpc::Status Await() {
    std::unique_lock<std::mutex> lock(s_->mu);
    s_->cv.wait(lock, [this] { return done_; });
    return status_;
  }

  // After Await(): where the server redirected this stream to, if it did.
  std::optional<std::string> redirect_owner() const { return RedirectOwner(context_, status_); }

  // Under s_->mu.
  int new_answers() const { return new_answers_; }
  bool simulated_drop() const { return simulated_drop_; }

  // Starts whatever can be started now: writes while the window has room,
  // the half-close when everything is sent, the hold release at the end.
  // From reactions and from the thread that owns the call.
  void Kick() {
    std::unique_lock<std::mutex> lock(s_->mu);
    KickLocked(lock);
  }

  // For other threads (the producer): pin under s_->mu while the call is
  // still current, then KickAndUnpin() without the lock.
  void PinLocked() { ++ext_pins_; }
  void KickAndUnpin() {
    std::unique_lock<std::mutex> lock(s_->mu);
    --ext_pins_;
    KickLocked(lock);
  }

 private:
  void KickLocked(std::unique_lock<std::mutex>& lock) {
    for (;;) {
      const Actions a = DecideLocked();
      if (a.remove_hold) {
        lock.unlock();
        RemoveHold();  // may lead to OnDone: `this` is off limits afterwards
        return;
      }
      if (a.write == nullptr && !a.writes_done) return;
      ++ext_pins_;
      lock.unlock();
      if (a.write != nullptr) StartWrite(a.write);
      if (a.writes_done) StartWritesDone();
      lock.lock();
      --ext_pins_;
    }
  }

 public:
  void OnWriteDone(bool ok) override {
    {
      std::lock_guard<std::mutex> lock(s_->mu);
      write_in_flight_ = false;
      writing_.reset();
      if (!ok) ended_ = true;
    }
    Kick();
  }

  void OnReadDone(bool ok) override {
    if (!ok) {
      {
        std::lock_guard<std::mutex> lock(s_->mu);
        ended_ = true;
      }
      Kick();
      return;
    }
    std::optional<PoseRecord> record;
    bool cancel = false;
    int num_answered = 0;
    {
      std::lock_guard<std::mutex> lock(s_->mu);
      if (s_->unacked.empty() ||
          response_.frame_index() != static_cast<uint64_t>(s_->unacked.front().source_index)) {
        s_->fatal = absl::InternalError(
            absl::StrCat("server answered frame ", response_.frame_index(), " but frame ",
                         s_->unacked.empty() ? std::string("(none)")
                                             : std::to_string(s_->unacked.front().source_index),
                         " was expected next"));
        cancel = true;
      } else {
        record = RecordLocked(s_->unacked.front());
        s_->unacked.pop_front();
        s_->cv.notify_all();  // room for the producer
        ++new_answers_;
        num_answered = s_->num_answered;
      }
    }
    if (record.has_value() && s_->options.on_pose) s_->options.on_pose(*record);
    if (!cancel && s_->options.drop_link_after && s_->options.drop_link_after(num_answered)) {
      std::lock_guard<std::mutex> lock(s_->mu);
      simulated_drop_ = true;
      cancel = true;
    }
    if (cancel) {
      {
        std::lock_guard<std::mutex> lock(s_->mu);
        ended_ = true;
      }
      context_.TryCancel();
    } else {
      StartRead(&response_);
    }
    Kick();
  }

  void OnDone(const grpc::Status& status) override {
    std::lock_guard<std::mutex> lock(s_->mu);
    status_ = status;
    done_ = true;
    if (s_->call == this) s_->call = nullptr;
    s_->cv.notify_all();
    // The owner may destroy us as soon as the lock is released.
  }

 private:
  struct Actions {
    const v1::Frame* write = nullptr;
    bool writes_done = false;
    bool remove_hold = false;
  };

  Actions DecideLocked() {
    Actions a;
    if (done_ || hold_removed_) return a;
    if (!ended_ && !write_in_flight_ && !writes_done_) {
      if (!s_->unsent.empty() &&
          static_cast<int>(s_->unacked.size()) < std::max(1, s_->options.window)) {
        Outgoing out = std::move(s_->unsent.front());
        s_->unsent.pop_front();
        out.sent = SteadyClock::now();
        if (!s_->first_send.has_value()) s_->first_send = out.sent;
        s_->bytes_sent += out.bytes;
        writing_ = out.frame;
        s_->unacked.push_back(std::move(out));
        write_in_flight_ = true;
        a.write = writing_.get();
        s_->cv.notify_all();  // the producer may refill
      } else if (s_->unsent.empty() && s_->producer_done) {
        writes_done_ = true;
        a.writes_done = true;
      }
    }
    // Released in a decision of its own, once nobody else is starting an
    // operation, so nothing is started after it.
    if (a.write == nullptr && !a.writes_done && ext_pins_ == 0 && (writes_done_ || ended_)) {
      hold_removed_ = true;
      a.remove_hold = true;
    }
    return a;
  }

  PoseRecord RecordLocked(const Outgoing& out) {
    const SteadyClock::time_point now = SteadyClock::now();
    PoseRecord r;
    r.source_index = out.source_index;
    r.frame_index = response_.frame_index();
    r.latency_ms = MsBetween(out.sent, now);
    r.replayed = response_.replayed();
    r.error = wire::FrameErrorFromProto(response_);
    if (r.error.ok()) {
      absl::StatusOr<TrackResult> result = wire::TrackResultFromProto(response_);
      if (result.ok()) {
        r.result = *std::move(result);
      } else {
        r.error = absl::InternalError(
            absl::StrCat("server sent a malformed pose: ", result.status().message()));
      }
    }
    r.server_total_ms = response_.server_timings().total_ms();
    r.server_decode_ms = response_.server_timings().decode_ms();
    r.server_queue_ms = response_.server_timings().queue_ms();
    if (!s_->answers[out.source_index].has_value()) ++s_->num_answered;
    s_->answers[out.source_index] = r;
    s_->last_answer = now;
    return r;
  }

  StreamState* const s_;
  grpc::ClientContext context_;
  v1::PoseUpdate response_;                   // gRPC's between StartRead and OnReadDone
  std::shared_ptr<const v1::Frame> writing_;  // gRPC's between StartWrite and OnWriteDone
  // Under s_->mu:
  bool write_in_flight_ = false;
  bool writes_done_ = false;
  bool ended_ = false;  // the stream failed or finished: no more writes
  bool hold_removed_ = false;
  bool done_ = false;
  bool simulated_drop_ = false;
  int ext_pins_ = 0;
  int new_answers_ = 0;
  grpc::Status status_;
};

void ProducerLoop(StreamState* s) {
  const int n = s->source.num_frames();
  const SteadyClock::time_point start = SteadyClock::now();
  for (int i = 0; i < n; ++i) {
    {
      std::unique_lock<std::mutex> lock(s->mu);
      if (s->options.rate_hz > 0.0) {
        // Real-time playback: frame i leaves at start + i / rate.
        const auto due = start + std::chrono::duration_cast<SteadyClock::duration>(
                                     std::chrono::duration<double>(i / s->options.rate_hz));
        s->cv.wait_until(lock, due, [s] { return s->stop; });
      }
      s->cv.wait(lock, [s] {
        return s->stop || static_cast<int>(s->unsent.size() + s->unacked.size()) < s->capacity();
      });
      if (s->stop) return;
    }
    absl::StatusOr<v1::Frame> frame = s->source.Load(i);
    TrackCall* call = nullptr;
    {
      std::lock_guard<std::mutex> lock(s->mu);
      if (!frame.ok()) {
        s->producer_status = absl::Status(
            frame.status().code(), absl::StrCat("frame ", i, ": ", frame.status().message()));
        s->producer_done = true;
      } else {
        frame->set_session_id(s->session_id);
        frame->set_frame_index(static_cast<uint64_t>(i));
        Outgoing out;
        out.source_index = i;
        out.bytes = static_cast<int64_t>(frame->ByteSizeLong());
        out.frame = std::make_shared<const v1::Frame>(*std::move(frame));
        s->unsent.push_back(std::move(out));
        if (i + 1 == n) s->producer_done = true;
      }
      call = s->call;
      if (call != nullptr) call->PinLocked();
    }
    // Pinned, the call keeps its hold and cannot reach OnDone under us.
    if (call != nullptr) call->KickAndUnpin();
    if (!frame.ok()) return;
  }
  std::lock_guard<std::mutex> lock(s->mu);
  s->producer_done = true;
}

}  // namespace

std::unique_ptr<FrameSource> MakeSequenceFrameSource(const SequenceInput* input,
                                                     FrameEncoding encoding, int jpeg_quality) {
  return std::make_unique<SequenceFrameSource>(input, encoding, jpeg_quality);
}

SessionSpec SessionSpecForSequence(const SequenceInput& input, const StereoOdometryOptions& options,
                                   const std::string& label) {
  SessionSpec spec;
  if (input.raw_calibration().has_value()) {
    spec.raw = *input.raw_calibration();
  } else {
    spec.rig = input.rig();
  }
  spec.options = options;
  spec.label = label;
  return spec;
}

absl::StatusOr<std::unique_ptr<FrameSource>> PreloadFrames(const FrameSource& inner,
                                                           int64_t max_bytes) {
  std::vector<absl::StatusOr<v1::Frame>> frames;
  frames.reserve(inner.num_frames());
  int64_t total = 0;
  for (int i = 0; i < inner.num_frames(); ++i) {
    frames.push_back(inner.Load(i));
    if (frames.back().ok()) total += static_cast<int64_t>(frames.back()->ByteSizeLong());
    if (total > max_bytes) {
      return absl::ResourceExhaustedError(absl::StrCat("preloading: the first ", i + 1,
                                                       " frames already take ", total,
                                                       " bytes, over the limit of ", max_bytes));
    }
  }
  return std::make_unique<PreloadedFrameSource>(std::move(frames));
}

double Percentile(std::vector<double> values, double percent) {
  if (values.empty()) return 0.0;
  std::sort(values.begin(), values.end());
  const double rank = std::ceil(percent / 100.0 * static_cast<double>(values.size()));
  const size_t index =
      static_cast<size_t>(std::clamp(rank - 1.0, 0.0, static_cast<double>(values.size() - 1)));
  return values[index];
}

absl::StatusOr<StreamResult> StreamFrames(VoServiceClient& client, const std::string& session_id,
                                          const FrameSource& source, const StreamOptions& options) {
  const int n = source.num_frames();
  StreamResult result;
  if (n == 0) return result;
  StreamState state(source, options, session_id);
  state.answers.resize(n);
  std::thread producer(ProducerLoop, &state);

  absl::Status error;
  int failures = 0;
  int redirects = 0;
  absl::Duration backoff = options.initial_backoff;
  for (;;) {
    int remaining = 0;
    {
      std::lock_guard<std::mutex> lock(state.mu);
      if (state.num_answered == n || !state.fatal.ok()) break;
      if (state.producer_done && !state.producer_status.ok() && state.unsent.empty() &&
          state.unacked.empty()) {
        break;  // everything loadable was answered
      }
      // Resend what the last attempt left unanswered, in order, first.
      while (!state.unacked.empty()) {
        state.unsent.push_front(std::move(state.unacked.back()));
        state.unacked.pop_back();
      }
      remaining = n - state.num_answered;
    }
    absl::Duration per_frame = options.per_frame_deadline;
    if (options.rate_hz > 0.0)
      per_frame = std::max(per_frame, absl::Seconds(2.0 / options.rate_hz));
    auto call = std::make_unique<TrackCall>(
        &state, absl::Now() + options.base_deadline + remaining * per_frame);
    // Held for the call: a redirect replaces the client's route, not the stub.
    const std::shared_ptr<v1::VisualOdometry::Stub> stub = client.StubForSession(session_id);
    call->Start(stub.get());
    const grpc::Status status = call->Await();
    const std::optional<std::string> owner = call->redirect_owner();
    bool progress = false;
    bool simulated = false;
    int first_unanswered = -1;
    {
      std::lock_guard<std::mutex> lock(state.mu);
      progress = call->new_answers() > 0;
      simulated = call->simulated_drop();
      if (state.num_answered == n || !state.fatal.ok()) break;
      if (state.producer_done && !state.producer_status.ok() && state.unsent.empty() &&
          state.unacked.empty()) {
        break;
      }
      if (!state.unacked.empty())
        first_unanswered = state.unacked.front().source_index;
      else if (!state.unsent.empty())
        first_unanswered = state.unsent.front().source_index;
    }
    call.reset();
    if (status.ok() && !simulated) {
      error = absl::InternalError("the server ended the stream before answering every frame");
      break;
    }
    // Another replica owns the session: go there at once (no backoff, not
    // a failure); the frames without an answer are resent to it.
    if (!simulated && owner.has_value() && client.FollowOwner(session_id, *owner, &redirects)) {
      ++result.num_redirects;
      continue;
    }
    if (!simulated && !IsRetryable(status.error_code())) {
      error = absl::Status(FromGrpcStatus(status).code(),
                           absl::StrCat("Track stream failed: ", status.error_message()));
      break;
    }
    if (progress) {
      failures = 0;
      backoff = options.initial_backoff;
    } else if (++failures > options.max_reconnects) {
      error = absl::UnavailableError(
          absl::StrCat("gave up after ", options.max_reconnects,
                       " failed reconnect attempts; last error: ", status.error_message()));
      break;
    }
    ++result.num_reconnects;
    LOG(WARNING) << "Track stream broke (" << (simulated ? "simulated link drop" : "")
                 << status.error_code() << " " << status.error_message()
                 << "); resuming from frame " << first_unanswered;
    if (!simulated) {
      std::this_thread::sleep_for(absl::ToChronoMilliseconds(backoff));
      backoff = std::min(backoff * 2, options.max_backoff);
    }
  }
  {
    std::lock_guard<std::mutex> lock(state.mu);
    state.stop = true;
    state.cv.notify_all();
  }
  producer.join();

  if (!state.fatal.ok()) return state.fatal;
  if (!error.ok()) return error;
  if (!state.producer_status.ok()) return state.producer_status;

  std::vector<double> latencies, added;
  latencies.reserve(n);
  added.reserve(n);
  for (std::optional<PoseRecord>& answer : state.answers) {
    if (!answer.has_value()) return absl::InternalError("a frame was left without an answer");
    if (!answer->error.ok()) ++result.num_frame_errors;
    if (answer->replayed) ++result.num_replayed;
    latencies.push_back(answer->latency_ms);
    if (answer->error.ok() && !answer->replayed) {
      added.push_back(answer->latency_ms - answer->result.timings.total_ms);
    }
    result.poses.push_back(*std::move(answer));
  }
  result.bytes_sent = state.bytes_sent;
  if (state.first_send.has_value()) {
    result.wall_time_s =
        std::chrono::duration<double>(state.last_answer - *state.first_send).count();
    // On the system clock, so runs in different processes can be lined up.
    const absl::Time now = absl::Now();
    const SteadyClock::time_point steady_now = SteadyClock::now();
    result.first_send_time = now - absl::FromChrono(steady_now - *state.first_send);
    result.last_answer_time = now - absl::FromChrono(steady_now - state.last_answer);
  }
  result.fps = result.wall_time_s > 0.0 ? n / result.wall_time_s : 0.0;
  result.latency_p50_ms = Percentile(latencies, 50.0);
  result.latency_p99_ms = Percentile(latencies, 99.0);
  result.added_latency_p50_ms = Percentile(added, 50.0);
  result.added_latency_p99_ms = Percentile(added, 99.0);
  return result;
}

}  // namespace vo::client
