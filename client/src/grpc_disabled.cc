// Stand-ins for the gRPC subcommands in a build without the service
// (-DVO_BUILD_SERVICE=OFF, or no proto/ target). Only compiled then.

#include <iostream>

#include "commands.h"
#include "flags.h"

namespace vo::client {
namespace {

absl::Status Unavailable(const char* command) {
  std::cerr << "vo_client " << command
            << ": this vo_client was built without the gRPC service "
               "(configure with -DVO_BUILD_SERVICE=ON)\n";
  return ReportedFailure();
}

}  // namespace

absl::Status CliStream() { return Unavailable("stream"); }
absl::Status CliWatch() { return Unavailable("watch"); }
absl::Status CliSessions() { return Unavailable("sessions"); }
absl::Status CliHealth() { return Unavailable("health"); }
absl::Status CliBatch() { return Unavailable("batch"); }

}  // namespace vo::client
