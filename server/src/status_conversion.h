#ifndef VO_SERVER_SRC_STATUS_CONVERSION_H_
#define VO_SERVER_SRC_STATUS_CONVERSION_H_

#include <grpcpp/support/status.h>

#include "absl/status/status.h"
#include "vo/v1/visual_odometry.pb.h"

namespace vo::server {

// The one place where absl::Status becomes a gRPC status (RPC level) or a
// FrameError (per frame, inside a PoseUpdate). Both use the google.rpc.Code
// numbering, so the code is kept and the message copied.
grpc::Status ToGrpcStatus(const absl::Status& status);
void ToFrameError(const absl::Status& status, vo::v1::FrameError* error);

}  // namespace vo::server

#endif  // VO_SERVER_SRC_STATUS_CONVERSION_H_
