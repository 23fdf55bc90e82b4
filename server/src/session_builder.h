#ifndef VO_SERVER_SRC_SESSION_BUILDER_H_
#define VO_SERVER_SRC_SESSION_BUILDER_H_

#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "metrics.h"
#include "session.h"
#include "vo/v1/visual_odometry.pb.h"
#include "vo_service.h"
#include "worker_pool.h"

namespace vo::server {

// The (unregistered) session a CreateSessionRequest asks for, for a new
// session and for one continued from its checkpoint alike. Validates the
// label, the calibration (within options.limits.max_image_pixels, before
// anything is allocated for the images) and the engine options over
// options.engine_defaults; InvalidArgument naming the field otherwise.
// Builds rectification maps and the engine: milliseconds, so not on a gRPC
// callback thread.
absl::StatusOr<std::shared_ptr<Session>> BuildSession(const vo::v1::CreateSessionRequest& request,
                                                      const std::string& principal,
                                                      const std::string& id,
                                                      const VoServiceOptions& options,
                                                      WorkerPool* pool, Metrics* metrics);

}  // namespace vo::server

#endif  // VO_SERVER_SRC_SESSION_BUILDER_H_
