// Links the installed vo::client and talks to a vo_server given as argv[1]:
// prints the health status and the number of sessions.
#include <iostream>

#include "vo/client/stream_client.h"
#include "vo/client/vo_service_client.h"

int main(int argc, char** argv) {
  if (argc != 2) {
    std::cerr << "usage: consumer HOST:PORT\n";
    return 2;
  }
  vo::client::ChannelOptions options;
  options.target = argv[1];
  std::unique_ptr<vo::client::VoServiceClient> client =
      vo::client::VoServiceClient::Connect(options);
  absl::StatusOr<std::string> health = client->CheckHealth("", absl::Seconds(10));
  if (!health.ok()) {
    std::cerr << health.status() << "\n";
    return 1;
  }
  absl::StatusOr<std::vector<vo::v1::SessionInfo>> sessions = client->ListSessions();
  if (!sessions.ok()) return 1;
  std::cout << *health << " " << sessions->size()
            << " sessions, p50 of {1,2,3} = " << vo::client::Percentile({1.0, 2.0, 3.0}, 50.0)
            << "\n";
  return 0;
}
