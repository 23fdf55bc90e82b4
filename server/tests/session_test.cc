// Session without gRPC: the hand-offs between the thread that submits
// frames, the worker pool that decodes and tracks them, and readers (Info,
// the trajectory, watchers). This is the server's concurrency that
// ThreadSanitizer can check with Debian's uninstrumented gRPC (the RPC tests
// cannot be: docs/ROBUSTNESS.md, "What TSan cannot see").

#include "session.h"

#include <gtest/gtest.h>

#include <atomic>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include "metrics.h"
#include "proto_conversion.h"
#include "service_harness.h"
#include "worker_pool.h"

namespace vo::server {
namespace {

namespace v1 = ::vo::v1;
using testing::Sample;
using testing::SampleFrame;

class CountingWatcher final : public SessionWatcher {
 public:
  void PinForNotify() override {
    std::lock_guard<std::mutex> lock(mu_);
    ++pins_;
  }
  void NotifyAndUnpin() override {
    std::lock_guard<std::mutex> lock(mu_);
    ++notifications_;
    --pins_;
  }
  int notifications() const {
    std::lock_guard<std::mutex> lock(mu_);
    return notifications_;
  }
  int pins() const {
    std::lock_guard<std::mutex> lock(mu_);
    return pins_;
  }

 private:
  mutable std::mutex mu_;
  int pins_ = 0;
  int notifications_ = 0;
};

std::shared_ptr<Session> MakeSession(WorkerPool* pool, Metrics* metrics) {
  SessionConfig config;
  config.rig = Sample().rig();
  config.input_size = config.rig.image_size;
  config.options.num_threads = 1;
  absl::StatusOr<std::unique_ptr<StereoOdometry>> engine =
      StereoOdometry::Create(config.rig, config.options);
  EXPECT_TRUE(engine.ok()) << engine.status();
  return std::make_shared<Session>("session-test", config, *std::move(engine), pool, metrics,
                                   [] { return absl::Now(); });
}

TEST(Session, AnswersEveryFrameOnceInOrderWhileOthersRead) {
  constexpr int kFrames = 12;
  WorkerPool pool(2);
  Metrics metrics;
  std::shared_ptr<Session> session = MakeSession(&pool, &metrics);
  CountingWatcher watcher;
  session->AddWatcher(&watcher);
  session->AttachStream();

  std::mutex mu;
  std::condition_variable cv;
  std::vector<v1::PoseUpdate> answers;
  // Converted as the reactors do, at the edge.
  auto done = [&](FrameAnswer answer) {
    std::lock_guard<std::mutex> lock(mu);
    answers.push_back(PoseUpdateFromAnswer(answer));
    cv.notify_all();
  };

  // Readers race the workers the whole time.
  std::atomic<bool> stop{false};
  std::atomic<int> reads{0};
  std::thread reader([&] {
    while (!stop.load()) {
      const SessionInfo info = session->Info();
      EXPECT_LE(info.frames_processed, static_cast<uint64_t>(kFrames));
      EXPECT_LE(session->trajectory().size(), static_cast<size_t>(kFrames));
      (void)session->last_processed_index();
      reads.fetch_add(1);
      std::this_thread::yield();
    }
  });

  for (int i = 0; i < kFrames; ++i)
    session->Submit(IncomingFrameFromProto(SampleFrame(session->id(), i)), absl::OkStatus(), done);
  // A frame refused on arrival, then a resend of frame 5 (a replay).
  session->Submit(IncomingFrameFromProto(SampleFrame(session->id(), kFrames)),
                  absl::InvalidArgumentError("bad frame"), done);
  session->Submit(IncomingFrameFromProto(SampleFrame(session->id(), 5)), absl::OkStatus(), done);

  {
    std::unique_lock<std::mutex> lock(mu);
    cv.wait(lock, [&] { return answers.size() == kFrames + 2; });
  }
  stop.store(true);
  reader.join();
  session->DetachStream();
  session->RemoveWatcher(&watcher);
  session->Close();
  pool.Shutdown();

  ASSERT_EQ(answers.size(), static_cast<size_t>(kFrames + 2));
  for (int i = 0; i < kFrames; ++i) {
    EXPECT_EQ(answers[i].frame_index(), static_cast<uint64_t>(i));
    EXPECT_FALSE(answers[i].has_error()) << answers[i].error().message();
    EXPECT_FALSE(answers[i].replayed());
    EXPECT_TRUE(std::isfinite(answers[i].world_from_cam().translation().z()));
  }
  EXPECT_EQ(answers[1].state(), v1::TRACKING_STATE_TRACKING);
  // The sample moves forward about 0.7 m a frame: z grows.
  EXPECT_GT(answers[kFrames - 1].world_from_cam().translation().z(), 0.3 * (kFrames - 1));
  EXPECT_EQ(answers[kFrames].frame_index(), static_cast<uint64_t>(kFrames));
  EXPECT_EQ(answers[kFrames].error().code(), static_cast<int>(absl::StatusCode::kInvalidArgument));
  EXPECT_EQ(answers[kFrames + 1].frame_index(), 5u);
  EXPECT_TRUE(answers[kFrames + 1].replayed());
  EXPECT_EQ(answers[kFrames + 1].world_from_cam().SerializeAsString(),
            answers[5].world_from_cam().SerializeAsString());

  const SessionInfo info = session->Info();
  EXPECT_EQ(info.frames_processed, static_cast<uint64_t>(kFrames));
  EXPECT_EQ(info.frames_replayed, 1u);
  EXPECT_EQ(info.frames_rejected, 1u);
  EXPECT_EQ(session->trajectory().size(), static_cast<size_t>(kFrames));
  EXPECT_GE(watcher.notifications(), 1);
  EXPECT_EQ(watcher.pins(), 0);
  EXPECT_GT(reads.load(), 0);
}

// Collects a session's answers; Wait blocks until `n` have arrived.
class Answers {
 public:
  Session::FrameDone Callback() {
    return [this](FrameAnswer answer) {
      std::lock_guard<std::mutex> lock(mu_);
      answers_.push_back(std::move(answer));
      cv_.notify_all();
    };
  }
  std::vector<FrameAnswer> Wait(size_t n) {
    std::unique_lock<std::mutex> lock(mu_);
    cv_.wait(lock, [&] { return answers_.size() >= n; });
    return answers_;
  }

 private:
  std::mutex mu_;
  std::condition_variable cv_;
  std::vector<FrameAnswer> answers_;
};

// A frame whose images cannot be decoded, counting the attempts.
IncomingFrame UndecodableFrame(uint64_t index, std::atomic<int>* decodes) {
  IncomingFrame frame;
  frame.index = index;
  frame.timestamp_ns = Sample().timestamps_ns()[index];
  frame.decode = [decodes](cv::Size) -> absl::StatusOr<StereoFrame> {
    decodes->fetch_add(1);
    return absl::InvalidArgumentError("left image is empty");
  };
  return frame;
}

TEST(Session, DecidesReplaysItselfWithoutLookingAtTheImages) {
  WorkerPool pool(2);
  Metrics metrics;
  std::shared_ptr<Session> session = MakeSession(&pool, &metrics);
  Answers answers;
  for (int i = 0; i < 2; ++i) {
    session->Submit(IncomingFrameFromProto(SampleFrame(session->id(), i)), absl::OkStatus(),
                    answers.Callback());
  }
  answers.Wait(2);
  std::atomic<int> decodes{0};
  // Known to be a replay when it arrives: answered from the trajectory,
  // never decoded.
  session->Submit(UndecodableFrame(1, &decodes), absl::OkStatus(), answers.Callback());
  // A resend that overtakes its original (queued, not processed yet): the
  // decision at the head of the queue makes it a replay too.
  session->Submit(IncomingFrameFromProto(SampleFrame(session->id(), 2)), absl::OkStatus(),
                  answers.Callback());
  session->Submit(UndecodableFrame(2, &decodes), absl::OkStatus(), answers.Callback());
  // A new frame whose images do not decode is that frame's error.
  session->Submit(UndecodableFrame(3, &decodes), absl::OkStatus(), answers.Callback());
  const std::vector<FrameAnswer> got = answers.Wait(6);
  session->Close();
  pool.Shutdown();

  ASSERT_EQ(got.size(), 6u);
  EXPECT_TRUE(got[2].status.ok()) << got[2].status;
  EXPECT_TRUE(got[2].replayed);
  EXPECT_EQ(got[2].entry.result.world_from_cam.translation,
            got[1].entry.result.world_from_cam.translation);
  EXPECT_TRUE(got[3].status.ok()) << got[3].status;
  EXPECT_FALSE(got[3].replayed);
  EXPECT_TRUE(got[4].status.ok()) << got[4].status;
  EXPECT_TRUE(got[4].replayed);
  EXPECT_EQ(got[4].entry.result.world_from_cam.translation,
            got[3].entry.result.world_from_cam.translation);
  EXPECT_EQ(got[5].frame_index, 3u);
  EXPECT_EQ(got[5].status.code(), absl::StatusCode::kInvalidArgument);
  // Frame 1's resend is never decoded; frame 3 is (and the overtaking resend
  // only when it arrives before its original is tracked).
  EXPECT_GE(decodes.load(), 1);
  EXPECT_LE(decodes.load(), 2);
  EXPECT_EQ(session->Info().frames_replayed, 2u);
}

}  // namespace
}  // namespace vo::server
