// Follows a vo_server session and prints the distance it travels, like
// follow_session.py: watch_session HOST:PORT SESSION_ID [MAX_POSES]
// (bearer token from $VO_TOKEN). Ends when the session is closed.
#include <Eigen/Core>
#include <cstdlib>
#include <iostream>
#include <optional>

#include "vo/client/vo_service_client.h"

int main(int argc, char** argv) {
  if (argc < 3) {
    std::cerr << "usage: watch_session HOST:PORT SESSION_ID [MAX_POSES]\n";
    return 2;
  }
  vo::client::ChannelOptions options;
  options.target = argv[1];
  if (const char* token = std::getenv("VO_TOKEN")) options.bearer_token = token;
  const long max_poses = argc > 3 ? std::atol(argv[3]) : 0;
  long num_poses = 0;
  double distance_m = 0.0;
  std::optional<Eigen::Vector3d> last;
  const absl::Status status = vo::client::VoServiceClient::Connect(options)->Watch(
      argv[2], /*from_frame=*/0, [&](const vo::v1::PoseUpdate& pose) {
        if (pose.has_error()) return true;  // a rejected frame has no pose
        const vo::v1::Vector3& t = pose.world_from_cam().translation();
        const Eigen::Vector3d position(t.x(), t.y(), t.z());
        if (last) distance_m += (position - *last).norm();
        last = position;
        std::cout << "frame " << pose.frame_index() << ": " << distance_m << " m\n";
        return ++num_poses != max_poses;
      });
  if (!status.ok()) {
    std::cerr << status << "\n";  // NOT_FOUND: no such session; UNAVAILABLE: no server
    return 1;
  }
  std::cout << "distance_m=" << distance_m << "\n";
  return 0;
}
