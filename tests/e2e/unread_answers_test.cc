// A client that writes full-size frames and never reads an answer: the
// server reads only --max_frames_in_flight ahead of the answers it could
// write, so HTTP/2 flow control stops the writer and the server's memory
// stays flat, instead of buffering the 156 MB the client tries to send.

#include <gmock/gmock.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <iostream>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_format.h"
#include "process_util.h"
#include "sample_session.h"
#include "test_support.h"
#include "vo/client/sequence_input.h"
#include "vo/client/stream_client.h"
#include "vo/client/vo_service_client.h"

namespace vo::e2e {
namespace {

using vo::client::VoServiceClient;

// 300 pairs of full 1241x376 KITTI PNGs: 156 MB of payload, far more than
// any buffer in the path should hold.
constexpr int kFramesToWrite = 300;
constexpr int kMaxFramesInFlight = 4;
constexpr int64_t kFramePeriodNs = 100'000'000;
constexpr int kClientWindowBytes = 4096;

// The sample's 30 stored PNG pairs, read once.
struct SamplePngs {
  SamplePngs() {
    for (int i = 0; i < 30; ++i) {
      left.push_back(ReadWholeFile(absl::StrFormat("%s/image_0/%06d.png", Sample(), i)));
      right.push_back(ReadWholeFile(absl::StrFormat("%s/image_1/%06d.png", Sample(), i)));
    }
  }
  std::vector<std::string> left;
  std::vector<std::string> right;
};

// Frame `index` cycles through the sample's images; its timestamp keeps
// increasing, so every frame is valid (the jump back every 30 frames is a
// large motion, answered like any other frame).
vo::v1::Frame MakeFrame(const SamplePngs& pngs, const std::string& session_id, int index) {
  vo::v1::Frame frame;
  frame.set_session_id(session_id);
  frame.set_frame_index(static_cast<uint64_t>(index));
  frame.set_timestamp_ns(index * kFramePeriodNs);
  const size_t image = static_cast<size_t>(index) % pngs.left.size();
  frame.mutable_left()->set_encoding(vo::v1::IMAGE_ENCODING_PNG);
  frame.mutable_left()->set_data(pngs.left[image]);
  frame.mutable_right()->set_encoding(vo::v1::IMAGE_ENCODING_PNG);
  frame.mutable_right()->set_data(pngs.right[image]);
  return frame;
}

vo::v1::SessionInfo Info(VoServiceClient& client, const std::string& id) {
  absl::StatusOr<std::vector<vo::v1::SessionInfo>> sessions = client.ListSessions();
  EXPECT_TRUE(sessions.ok()) << sessions.status();
  if (sessions.ok()) {
    for (const vo::v1::SessionInfo& s : *sessions) {
      if (s.session_id() == id) return s;
    }
  }
  ADD_FAILURE() << "session " << id << " not listed";
  return {};
}

// Sends frames one at a time and reads each answer.
void TrackAndRead(VoServiceClient& client, const SamplePngs& pngs, const std::string& id, int first,
                  int count) {
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
  auto stream = client.stub()->Track(&context);
  for (int i = first; i < first + count; ++i) {
    ASSERT_TRUE(stream->Write(MakeFrame(pngs, id, i)));
    vo::v1::PoseUpdate update;
    ASSERT_TRUE(stream->Read(&update)) << "no answer to frame " << i;
    EXPECT_EQ(update.frame_index(), static_cast<uint64_t>(i));
    EXPECT_FALSE(update.replayed());
    EXPECT_FALSE(update.has_error()) << update.error().message();
  }
  stream->WritesDone();
  const grpc::Status status = stream->Finish();
  EXPECT_TRUE(status.ok()) << status.error_message();
}

TEST(UnreadAnswers, WritesStallMemoryStaysFlatAndTheSessionResumes) {
  const std::string dir = vo::testing::MakeTempDir("e2e");
  ServerProcess server(dir, {absl::StrCat("--max_frames_in_flight=", kMaxFramesInFlight),
                             "--workers=2", "--engine_threads=1"});
  ASSERT_GT(server.port(), 0);
  vo::client::ChannelOptions channel;
  channel.target = server.address();
  std::unique_ptr<VoServiceClient> client = VoServiceClient::Connect(channel);
  absl::StatusOr<vo::client::CreatedSession> stalled = client->CreateSession(SampleSpec("unread"));
  ASSERT_TRUE(stalled.ok()) << stalled.status();
  absl::StatusOr<vo::client::CreatedSession> other = client->CreateSession(SampleSpec("unread"));
  ASSERT_TRUE(other.ok()) << other.status();
  const SamplePngs pngs;
  // Both engines have run once, so their buffers are in the baseline.
  TrackAndRead(*client, pngs, stalled->id, 0, 1);
  TrackAndRead(*client, pngs, other->id, 0, 1);
  const int64_t baseline_kib = ResidentKib(server.process().pid());
  ASSERT_GT(baseline_kib, 0);

  // The non-reading client announces a 4 KiB receive window (about 15
  // answers of 257 bytes), so the stall comes after a few frames. With gRPC's default
  // window (64 KiB, grown by BDP probing) the server tracks all 300 frames
  // and the client's transport holds the answers: bounded too, but not a stall.
  grpc::ChannelArguments args;
  args.SetInt(GRPC_ARG_HTTP2_BDP_PROBE, 0);
  args.SetInt(GRPC_ARG_HTTP2_STREAM_LOOKAHEAD_BYTES, kClientWindowBytes);
  auto narrow = vo::v1::VisualOdometry::NewStub(
      grpc::CreateCustomChannel(server.address(), grpc::InsecureChannelCredentials(), args));
  grpc::ClientContext context;
  std::atomic<int> frames_accepted{0};
  std::thread writer([&] {
    auto stream = narrow->Track(&context);
    for (int i = 1; i < 1 + kFramesToWrite; ++i) {
      // Blocks once the server stops reading and the HTTP/2 windows are full.
      if (!stream->Write(MakeFrame(pngs, stalled->id, i))) break;
      ++frames_accepted;
    }
    const grpc::Status status = stream->Finish();
    EXPECT_EQ(status.error_code(), grpc::StatusCode::CANCELLED) << status.error_message();
  });

  // The stall: neither the writes accepted nor the frames processed move
  // for a whole second (polled, with a deadline).
  int64_t last_change_accepted = -1;
  uint64_t last_change_processed = 0;
  absl::Time last_change = absl::Now();
  const bool stalled_ok = PollUntil(
      [&] {
        const int accepted = frames_accepted.load();
        const uint64_t processed = Info(*client, stalled->id).frames_processed();
        if (accepted != last_change_accepted || processed != last_change_processed) {
          last_change_accepted = accepted;
          last_change_processed = processed;
          last_change = absl::Now();
        }
        return processed > 1 && absl::Now() - last_change >= absl::Seconds(1);
      },
      absl::Seconds(120));
  const int accepted_at_stall = frames_accepted.load();
  const uint64_t processed_at_stall = Info(*client, stalled->id).frames_processed();
  const int64_t stall_kib = ResidentKib(server.process().pid());
  EXPECT_TRUE(stalled_ok) << "the writer never stalled: " << accepted_at_stall << " accepted";

  // Another session is served normally meanwhile, and the stall holds.
  const absl::Time other_start = absl::Now();
  TrackAndRead(*client, pngs, other->id, 1, 5);
  const absl::Duration other_time = absl::Now() - other_start;
  EXPECT_EQ(Info(*client, other->id).frames_processed(), 6u);
  EXPECT_EQ(Info(*client, stalled->id).frames_processed(), processed_at_stall);
  EXPECT_EQ(frames_accepted.load(), accepted_at_stall);
  const int64_t peak_kib = std::max(stall_kib, ResidentKib(server.process().pid()));

  context.TryCancel();
  writer.join();

  std::cout << "unread answers: " << accepted_at_stall << " of " << kFramesToWrite
            << " writes accepted, " << processed_at_stall - 1
            << " frames processed at the stall; server RSS " << baseline_kib / 1024
            << " MiB before, " << peak_kib / 1024 << " MiB at the stall (+"
            << (peak_kib - baseline_kib) / 1024 << " MiB); other session 5 frames in " << other_time
            << "\n";
  // Processed: the answers the client's window holds, plus the frames in
  // flight. Accepted: those, plus what the server's HTTP/2 window and the
  // loopback socket buffers hold (measured 19 and 30-48 of 300, 16-35 MiB
  // of RSS growth including the engines' working memory; buffering every
  // frame would be 156 MB).
  EXPECT_GE(processed_at_stall - 1, static_cast<uint64_t>(kMaxFramesInFlight));
  EXPECT_LT(processed_at_stall - 1, 40u);
  EXPECT_LE(processed_at_stall - 1, static_cast<uint64_t>(accepted_at_stall));
  EXPECT_LT(accepted_at_stall, 100);
  EXPECT_LT(peak_kib - baseline_kib, 60 * 1024);

  // The cancelled stream's frames were kept; a new stream continues after
  // the last one the server processed.
  ASSERT_TRUE(PollUntil([&] { return Info(*client, stalled->id).num_track_streams() == 0; },
                        absl::Seconds(30)));
  const vo::v1::SessionInfo after = Info(*client, stalled->id);
  ASSERT_TRUE(after.has_last_frame_index());
  EXPECT_EQ(after.frames_processed(), after.last_frame_index() + 1);
  // Frames still in flight at the cancel were tracked; nothing more arrived.
  EXPECT_GE(after.frames_processed(), processed_at_stall);
  EXPECT_LE(after.frames_processed(), static_cast<uint64_t>(accepted_at_stall) + 1);
  const int next = static_cast<int>(after.last_frame_index()) + 1;
  TrackAndRead(*client, pngs, stalled->id, next, 3);
  const vo::v1::SessionInfo resumed = Info(*client, stalled->id);
  EXPECT_EQ(resumed.frames_processed(), after.frames_processed() + 3);
  EXPECT_EQ(resumed.last_frame_index(), static_cast<uint64_t>(next + 2));
  EXPECT_EQ(resumed.frames_rejected(), 0u);
  absl::StatusOr<vo::v1::GetTrajectoryResponse> poses = client->GetTrajectory(stalled->id);
  ASSERT_TRUE(poses.ok()) << poses.status();
  ASSERT_EQ(poses->poses_size(), static_cast<int>(resumed.frames_processed()));
  std::cout << "answer size " << poses->poses(1).ByteSizeLong() << " bytes\n";
}

}  // namespace
}  // namespace vo::e2e
