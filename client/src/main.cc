// vo_client <command> [--flag=value ...]
//
// Parses the command line (cli.h), runs the command and maps how it ended to
// the exit code: 0 ok, 1 failure, 2 usage error (see ExitCode in flags.h).

#include <glog/logging.h>

#include <iostream>
#include <opencv2/core/utility.hpp>

#include "absl/flags/usage.h"
#include "cli.h"
#include "flags.h"

int main(int argc, char** argv) {
  // The engine parallelises inside Track() with its own pool; OpenCV's pool
  // on top would oversubscribe the cores and make timings noisy.
  cv::setNumThreads(1);
  FLAGS_logtostderr = true;
  google::InitGoogleLogging(argv[0]);
  google::InstallFailureSignalHandler();
  absl::SetProgramUsageMessage("vo_client <command> [--flag=value ...]; see vo_client --help");

  const vo::client::CommandLine line = vo::client::ParseCommandLine(argc, argv);
  if (line.command == nullptr) {
    (line.exit_code == vo::client::kExitOk ? std::cout : std::cerr) << line.text;
    return line.exit_code;
  }
  if (!line.error.ok()) return vo::client::ExitCode(line.command->name, line.error);
  return vo::client::ExitCode(line.command->name, line.command->run());
}
