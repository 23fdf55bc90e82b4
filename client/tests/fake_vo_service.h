#ifndef VO_CLIENT_TESTS_FAKE_VO_SERVICE_H_
#define VO_CLIENT_TESTS_FAKE_VO_SERVICE_H_

// A fake vo.v1 server for the client's library tests: no engine, so the
// client's bookkeeping (reports, files, sessions) is what is tested.

#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <memory>
#include <mutex>
#include <string>

#include "absl/strings/str_cat.h"
#include "vo/v1/visual_odometry.grpc.pb.h"

namespace vo::client::testing {

namespace v1 = ::vo::v1;

// Accepts any session and answers each frame with a pose whose x is the
// frame index, or with a per-frame error for `error_frame`.
class FakeVoService final : public v1::VisualOdometry::Service {
 public:
  explicit FakeVoService(int error_frame = -1) : error_frame_(error_frame) {}

  grpc::Status CreateSession(grpc::ServerContext*, const v1::CreateSessionRequest* request,
                             v1::CreateSessionResponse* response) override {
    std::lock_guard<std::mutex> lock(mu_);
    ++num_created_;
    response->set_session_id("0123456789abcdef0123456789abcdef");
    *response->mutable_rectified_calibration() = request->calibration().rectified();
    return grpc::Status::OK;
  }

  grpc::Status CloseSession(grpc::ServerContext*, const v1::CloseSessionRequest*,
                            v1::CloseSessionResponse*) override {
    std::lock_guard<std::mutex> lock(mu_);
    ++num_closed_;
    return grpc::Status::OK;
  }

  grpc::Status Track(grpc::ServerContext*,
                     grpc::ServerReaderWriter<v1::PoseUpdate, v1::Frame>* stream) override {
    v1::Frame frame;
    while (stream->Read(&frame)) {
      v1::PoseUpdate update;
      update.set_frame_index(frame.frame_index());
      update.set_timestamp_ns(frame.timestamp_ns());
      if (static_cast<int>(frame.frame_index()) == error_frame_) {
        update.mutable_error()->set_code(3);
        update.mutable_error()->set_message("left image is 1x1, calibration expects 1241x376");
      } else {
        update.set_state(v1::TRACKING_STATE_TRACKING);
        update.mutable_world_from_cam()->mutable_rotation()->set_w(1.0);
        update.mutable_world_from_cam()->mutable_translation()->set_x(frame.frame_index());
      }
      if (!stream->Write(update)) break;
    }
    return grpc::Status::OK;
  }

  int num_created() {
    std::lock_guard<std::mutex> lock(mu_);
    return num_created_;
  }
  int num_closed() {
    std::lock_guard<std::mutex> lock(mu_);
    return num_closed_;
  }

 private:
  const int error_frame_;
  std::mutex mu_;
  int num_created_ = 0;
  int num_closed_ = 0;
};

// A FakeVoService on an ephemeral loopback port for the length of a test.
class FakeServerTest : public ::testing::Test {
 protected:
  // Returns the server's HOST:PORT.
  std::string StartFakeServer(int error_frame = -1) {
    service_ = std::make_unique<FakeVoService>(error_frame);
    grpc::ServerBuilder builder;
    int port = 0;
    builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port);
    builder.RegisterService(service_.get());
    server_ = builder.BuildAndStart();
    EXPECT_GT(port, 0);
    return absl::StrCat("127.0.0.1:", port);
  }
  void TearDown() override {
    if (server_) server_->Shutdown();
  }
  // An empty folder of this test's own: ctest runs the tests of one binary
  // as parallel processes, so a shared folder would be emptied under them.
  std::string TestDir() const {
    const ::testing::TestInfo* info = ::testing::UnitTest::GetInstance()->current_test_info();
    const std::string dir =
        absl::StrCat(VO_BINARY_DIR, "/test_tmp/", info->test_suite_name(), "_", info->name());
    std::filesystem::remove_all(dir);
    std::filesystem::create_directories(dir);
    return dir;
  }

  std::unique_ptr<FakeVoService> service_;
  std::unique_ptr<grpc::Server> server_;
};

}  // namespace vo::client::testing

#endif  // VO_CLIENT_TESTS_FAKE_VO_SERVICE_H_
