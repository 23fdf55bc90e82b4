#include "status_conversion.h"

#include <gtest/gtest.h>

namespace vo::server {
namespace {

TEST(ToGrpcStatus, KeepsCodeAndMessage) {
  EXPECT_TRUE(ToGrpcStatus(absl::OkStatus()).ok());
  const grpc::Status s = ToGrpcStatus(absl::NotFoundError("unknown session id 'ab'"));
  EXPECT_EQ(s.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(s.error_message(), "unknown session id 'ab'");
  // Every code keeps its number (both follow google.rpc.Code).
  for (int c = 1; c <= 16; ++c) {
    const absl::Status in(static_cast<absl::StatusCode>(c), "x");
    EXPECT_EQ(static_cast<int>(ToGrpcStatus(in).error_code()), c);
  }
}

TEST(ToFrameError, CarriesCodeNumberAndMessage) {
  vo::v1::FrameError error;
  ToFrameError(absl::FailedPreconditionError("timestamp 5 does not increase"), &error);
  EXPECT_EQ(error.code(), 9);
  EXPECT_EQ(error.message(), "timestamp 5 does not increase");
}

}  // namespace
}  // namespace vo::server
