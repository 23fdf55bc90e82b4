// Stand-ins for the gRPC subcommands in a build without the service
// (-DVO_BUILD_SERVICE=OFF, or no proto/ target). Only compiled then.

#include <iostream>

#include "commands.h"

namespace vo::client {
namespace {

int Unavailable(const char* command) {
  std::cerr << "vo_client " << command
            << ": this vo_client was built without the gRPC service "
               "(configure with -DVO_BUILD_SERVICE=ON)\n";
  return 1;
}

}  // namespace

int RunStreamCommand() { return Unavailable("stream"); }
int RunWatchCommand() { return Unavailable("watch"); }
int RunSessionsCommand() { return Unavailable("sessions"); }
int RunHealthCommand() { return Unavailable("health"); }
int RunBatchCommand() { return Unavailable("batch"); }

}  // namespace vo::client
